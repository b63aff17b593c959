"""Evaluate a trained run or a model-based controller: ``python -m agents.evaluate TARGET``.

``TARGET`` is a run folder written by ``train.py`` (``logs/sac/Formation6DOF-v0_1``) or a
controller name (``pd``, ``smc``, ``mpc``; see :data:`agents.CONTROLLERS`). One evaluation
serves both: any object with SB3's ``predict(obs, state, episode_start, deterministic)`` runs
``N`` episodes in parallel in one vector env, each env playing exactly one episode.

Printed and written to ``<out>/evaluation.yml``: success rate (the env's ``is_success`` at the
episode end), final and time-averaged position [m] and attitude [deg] errors (over the whole
episode and over the last ``--tail`` seconds), settling time (from when on the errors stay
inside the success tolerances), delta-v [m/s] and return, and -- with the ``opt`` extra --
each episode's fuel floor (:mod:`agents.optimal`, cached on disk) and the mean of delta-v /
floor (``delta_v_floor_ratio``; ``--no-floor`` skips it). Figures (PNG, in ``<out>``):

* ``trajectory_fig3.png`` -- relative position and velocity vs time (like the seed's Fig. 3);
* ``trajectory_fig4.png`` -- relative attitude quaternion and angular velocity (seed Fig. 4);
* ``errors.png`` -- position and attitude errors of every episode (log scale);
* ``learning_curve.png`` -- for runs: Monitor CSV returns and success, evaluations.npz;
* ``frames/frame_XXXX.png`` -- with ``--frames K``: K frames of the env's ``rgb_array`` render.

``--prefix P`` puts ``P`` before each file name (e.g. ``-o docs/figures --prefix sac_``).

Examples (``formation-evaluate`` is the same command, installed with the package)::

    python -m agents.evaluate logs/sac/Formation6DOF-v0_1 --episodes 20
    python -m agents.evaluate pd --episodes 50 --no-plots

Only load run folders you trust: loading a run unpickles the files in it (the SB3 model zips,
``vecnormalize.pkl``), and a pickle can run any code.

Bad flag values end in a one-line ``SystemExit("error: ...")`` naming the flag and what it
allows (:func:`check_args`), before any env is built or anything is written. ``--help``
imports neither torch nor SB3 from this module (they are imported after the flags are parsed).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.env_ids import DEFAULT_ENV, VEC_ENVS
from agents.run_folder import load_policy, model_file, read_run  # noqa: F401  (re-exported)

#: the largest ``--episodes`` (one env per episode, all in one vector env) and ``--frames``
MAX_EPISODES = 100_000
MAX_FRAMES = 10_000
#: the ``--load`` names besides a checkpoint step
LOAD_NAMES = ("best", "final", "last")
#: the hint where the ``opt`` extra (cvxpy, clarabel) is missing
OPT_HINT = 'pip install "formation-env[opt]" (in a source checkout: pip install -e ".[opt]")'


def make_venv(*args, **kwargs):
    """:func:`agents.envs.make_venv` (imported on first use: it imports SB3)."""
    from agents.envs import make_venv

    return make_venv(*args, **kwargs)


def _scalar(info, key):
    """``info[key]`` as a float, NaN where the env's info has no such scalar."""
    value = info.get(key)
    return float(value) if value is not None and np.ndim(value) == 0 else math.nan


def _source(venv):
    """The :class:`agents.controllers.PlantSource` of a Formation venv, None for other envs."""
    from agents.controllers import PlantSource

    try:
        return PlantSource(venv)
    except TypeError:
        return None


@dataclass
class Episode:
    """One recorded episode: per-step arrays, time first."""

    t: np.ndarray  # (T,) [s], time at the end of each step
    states: np.ndarray  # (T + 1, 26) physical states incl. the start (empty if the env has none)
    position_error: np.ndarray  # (T,) [m]
    attitude_error: np.ndarray  # (T,) [deg]
    actions: np.ndarray  # (T, act_dim) the policy's output (before the env's action map; a
    #                      residual run's correction alone)
    rewards: np.ndarray  # (T,)
    success: bool
    terminated: bool
    delta_v: float  # [m/s]
    target_p: np.ndarray | None = None
    target_q: np.ndarray | None = None
    final_info: dict = field(default_factory=dict)


def run_episodes(policy, venv, deterministic: bool = True, dt: float = 1.0) -> list[Episode]:
    """Play one episode in each env of the SB3 VecEnv ``venv`` with ``policy.predict``."""
    n = venv.num_envs
    obs = venv.reset()
    # the innermost VecEnv's reset infos (a wrapper's own ``reset_infos`` are empty dicts)
    reset_infos = list(getattr(venv.unwrapped, "reset_infos", None) or [{} for _ in range(n)])
    source = _source(venv)
    plant = source() if source is not None else None
    rec = [{"s": [], "pe": [], "ae": [], "a": [], "r": []} for _ in range(n)]
    for i in range(n):
        s = reset_infos[i].get("state") if i < len(reset_infos) else None
        if s is not None:
            rec[i]["s"].append(np.asarray(s, dtype=float))
    done_info: list[dict | None] = [None] * n
    active = np.ones(n, dtype=bool)
    lstm_state, episode_start = None, np.ones(n, dtype=bool)
    while active.any():
        actions, lstm_state = policy.predict(
            obs, state=lstm_state, episode_start=episode_start, deterministic=deterministic
        )
        obs, rewards, dones, infos = venv.step(actions)
        episode_start = dones
        for i in np.flatnonzero(active):
            info = infos[i]
            r = rec[i]
            if "state" in info:
                r["s"].append(np.asarray(info["state"], dtype=float))
            r["pe"].append(_scalar(info, "position_error"))
            r["ae"].append(_scalar(info, "attitude_error"))
            r["a"].append(np.asarray(actions[i], dtype=float))
            r["r"].append(float(rewards[i]))
            if dones[i]:
                active[i] = False
                done_info[i] = info
    episodes = []
    for i in range(n):
        r, info = rec[i], done_info[i] or {}
        steps = len(r["r"])
        terminated = not info.get("TimeLimit.truncated", False)
        episodes.append(
            Episode(
                t=dt * np.arange(1, steps + 1),
                states=np.array(r["s"]) if r["s"] else np.zeros((0, 26)),
                position_error=np.array(r["pe"]),
                attitude_error=np.array(r["ae"]),
                actions=np.array(r["a"]),
                rewards=np.array(r["r"]),
                success=bool(info.get("is_success", False)),
                terminated=terminated,
                delta_v=_scalar(info, "delta_v"),
                target_p=None if plant is None else plant.target_p[i],
                target_q=None if plant is None else plant.target_q[i],
                final_info={k: v for k, v in info.items() if np.ndim(v) == 0},
            )
        )
    return episodes


def settling_time(ep: Episode, tol_position: float, tol_attitude: float) -> float:
    """Time [s] from which both errors stay inside the tolerances to the end (NaN: never)."""
    inside = (ep.position_error <= tol_position) & (ep.attitude_error <= tol_attitude)
    if not len(inside) or not inside[-1]:
        return math.nan
    outside = np.flatnonzero(~inside)
    return float(ep.t[outside[-1]]) if len(outside) else 0.0


def episode_metrics(ep: Episode, tol_position=1.0, tol_attitude=1.0, tail=300.0) -> dict:
    """The scalar figures of one episode."""
    k_tail = max(0, len(ep.t) - round(tail / max(ep.t[0], 1e-9))) if len(ep.t) else 0
    tail_p = ep.position_error[k_tail:]
    tail_a = ep.attitude_error[k_tail:]
    return {
        "success": float(ep.success),
        "terminated": float(ep.terminated),
        "length": float(len(ep.t)),
        "return": float(np.sum(ep.rewards)),
        "final_position_error": float(ep.position_error[-1]) if len(ep.t) else math.nan,
        "final_attitude_error": float(ep.attitude_error[-1]) if len(ep.t) else math.nan,
        "mean_position_error": float(np.mean(ep.position_error)) if len(ep.t) else math.nan,
        "mean_attitude_error": float(np.mean(ep.attitude_error)) if len(ep.t) else math.nan,
        "tail_position_error": float(np.mean(tail_p)) if len(tail_p) else math.nan,
        "tail_attitude_error": float(np.mean(tail_a)) if len(tail_a) else math.nan,
        "settling_time": settling_time(ep, tol_position, tol_attitude),
        "delta_v": ep.delta_v,
    }


def summarize(metrics: list[dict]) -> dict:
    """Aggregate episode metrics: mean (and median for errors), settled fraction."""
    out: dict[str, Any] = {"episodes": len(metrics)}
    if not metrics:
        return out
    for key in metrics[0]:
        values = np.array([m[key] for m in metrics], dtype=float)
        finite = values[np.isfinite(values)]
        out[key] = float(np.mean(finite)) if len(finite) else math.nan
        if key.endswith("error") or key in ("delta_v", "settling_time"):
            out[f"{key}_median"] = float(np.median(finite)) if len(finite) else math.nan
    out["success_rate"] = out.pop("success")
    out["settled_fraction"] = float(np.mean([np.isfinite(m["settling_time"]) for m in metrics]))
    return out


def success_tolerances(venv) -> tuple[float, float]:
    """(position [m], attitude [deg]) success tolerances of a Formation env (1 m, 1 deg else)."""
    source = _source(venv)
    if source is None:
        return 1.0, 1.0
    task = source.spec.config.task
    return float(task.success_position), float(task.success_attitude_deg)


def evaluate(policy, venv, deterministic=True, tail=300.0):
    """Run one episode per env of ``venv``; return (summary dict, episodes, per-episode list)."""
    source = _source(venv)
    dt = 1.0 if source is None else float(source.spec.dt)
    t0 = time.perf_counter()
    episodes = run_episodes(policy, venv, deterministic=deterministic, dt=dt)
    wall = time.perf_counter() - t0
    tol_p, tol_a = success_tolerances(venv)
    metrics = [episode_metrics(ep, tol_p, tol_a, tail) for ep in episodes]
    summary = summarize(metrics)
    summary.update({"tolerance_position": tol_p, "tolerance_attitude": tol_a, "wall_time_s": wall})
    if episodes and all("formation_success" in ep.final_info for ep in episodes):
        # FormationMulti6DOF: one episode per follower row, every formation the same number of
        # rows, so the mean over rows is the mean over formations
        for key, info_key in (("formation_success_rate", "formation_success"),
                              ("collision_rate", "follower_collision")):
            summary[key] = float(np.mean([ep.final_info[info_key] for ep in episodes]))
    return summary, episodes, metrics


# --- figures ----------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectory(ep: Episode, out: Path, title: str, prefix: str = "") -> list[Path]:
    """The seed's Figures 3 and 4 for one episode (needs ``info['state']``)."""
    if not len(ep.states):
        return []
    from formation_env.dynamics import layout as L
    from formation_env.render import seed_figures

    x = ep.states
    t = np.arange(len(x)) * (ep.t[0] if len(ep.t) else 1.0)
    paths = [out / f"{prefix}trajectory_fig3.png", out / f"{prefix}trajectory_fig4.png"]
    return seed_figures(
        t, x[:, L.P], x[:, L.V], x[:, L.Q_R], x[:, L.W_R], title, paths, ep.target_p, ep.target_q
    )


def _save(fig, path: Path) -> Path:
    """Lay out, write (PNG, 110 dpi) and close ``fig``; return ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def plot_errors(
    episodes: list[Episode], out: Path, title: str, tol=(1.0, 1.0), prefix: str = ""
) -> Path | None:
    if not episodes or not np.isfinite(episodes[0].position_error).any():
        return None
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ep in episodes:
        color = "tab:green" if ep.success else "tab:red"
        ax[0].semilogy(ep.t, np.maximum(ep.position_error, 1e-4), color=color, lw=0.7, alpha=0.6)
        ax[1].semilogy(ep.t, np.maximum(ep.attitude_error, 1e-4), color=color, lw=0.7, alpha=0.6)
    ax[0].axhline(tol[0], color="k", ls="--", lw=0.8, label=f"success tolerance {tol[0]:g} m")
    ax[1].axhline(tol[1], color="k", ls="--", lw=0.8,
                  label=f"success tolerance {tol[1]:g} deg")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
    ax[0].set_ylabel("position error [m]")
    ax[1].set_ylabel("attitude error [deg]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"Errors of {len(episodes)} episodes (green: success): {title}")
    return _save(fig, out / f"{prefix}errors.png")


def read_monitor(run_dir: Path | str) -> dict[str, np.ndarray]:
    """All ``*monitor.csv`` files of a run (one per session), in time order, as arrays
    (``r``, ``l``, ``t`` and the info columns; ``t`` in seconds since the first file started).
    A small reader, so that plotting needs no pandas."""
    import csv
    import json

    rows, starts = [], []
    for path in sorted(Path(run_dir).glob("*monitor.csv")):
        with open(path) as f:
            header = f.readline()
            t_start = json.loads(header[1:])["t_start"] if header.startswith("#") else 0.0
            for row in csv.DictReader(f):
                rows.append((t_start + float(row["t"]), row))
        starts.append(t_start)
    rows.sort(key=lambda item: item[0])
    if not rows:
        return {}
    t0 = min(starts)
    out = {"t": np.array([t - t0 for t, _ in rows])}
    for key in rows[0][1]:
        if key == "t":
            continue
        values = []
        for _, row in rows:
            v = row.get(key, "")
            values.append(float(v == "True") if v in ("True", "False") else float(v or "nan"))
        out[key] = np.array(values)
    return out


def _rolling_mean(x: np.ndarray, window: int) -> np.ndarray:
    c = np.cumsum(np.insert(np.nan_to_num(x), 0, 0.0))
    k = np.arange(1, len(x) + 1)
    lo = np.maximum(0, k - window)
    return (c[k] - c[lo]) / (k - lo)


def plot_learning_curve(run_dir: Path, out: Path, prefix: str = "") -> Path | None:
    """Training returns and success (Monitor CSVs) and evaluations (evaluations.npz)."""
    mon = read_monitor(run_dir)
    npz = run_dir / "evaluations.npz"
    if not mon and not npz.is_file():
        return None
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    if mon:
        steps = np.cumsum(mon["l"])
        window = max(1, len(steps) // 20)
        ax[0].plot(steps, mon["r"], ".", ms=2, alpha=0.3, color="tab:blue")
        ax[0].plot(
            steps,
            _rolling_mean(mon["r"], window),
            color="tab:blue",
            label=f"training (mean of {window})",
        )
        if "is_success" in mon and np.isfinite(mon["is_success"]).any():
            ax[1].plot(
                steps, _rolling_mean(mon["is_success"], window), color="tab:blue", label="training"
            )
    if npz.is_file():
        data = np.load(npz)
        ts = data["timesteps"]
        mean, std = data["results"].mean(1), data["results"].std(1)
        ax[0].errorbar(ts, mean, std, color="tab:orange", marker="o", ms=3, label="evaluation")
        if "successes" in data.files and len(data["successes"]):
            ax[1].plot(
                ts, data["successes"].mean(1), "o-", color="tab:orange", ms=3, label="evaluation"
            )
    ax[0].set_ylabel("episode return")
    ax[1].set_ylabel("success rate")
    ax[1].set_xlabel("environment steps")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="best")
    fig.suptitle(f"Learning curve: {Path(run_dir).name}")
    return _save(fig, out / f"{prefix}learning_curve.png")


def render_frames(policy_factory, env_id, env_kwargs, seed, n_frames, out: Path, obs_fn=None):
    """Play one episode in a single ``rgb_array`` env and save ``n_frames`` evenly spaced frames.

    ``policy_factory(env)`` gives the policy for that env; ``obs_fn`` maps raw observations to
    the policy's (the run's VecNormalize).
    """
    import gymnasium as gym

    from agents.envs import time_limit_in_task

    plt = _plt()
    env = gym.make(env_id, render_mode="rgb_array",
                   **time_limit_in_task(env_id, env_kwargs or {}))
    policy = policy_factory(env)
    obs, _ = env.reset(seed=seed)
    horizon = _time_limit(env)
    keep = set(np.linspace(0, horizon - 1, n_frames).round().astype(int).tolist())
    folder = out / "frames"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(horizon):
        if k in keep:
            frame = env.render()
            if frame is not None:
                paths.append(folder / f"frame_{k:04d}.png")
                plt.imsave(paths[-1], np.asarray(frame))
        o = obs_fn(obs) if obs_fn else obs
        action, _ = policy.predict(o, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            if k + 1 >= horizon:
                break
            frame = env.render()
            if frame is not None:
                paths.append(folder / f"frame_{k + 1:04d}_end.png")
                plt.imsave(paths[-1], np.asarray(frame))
            break
    env.close()
    return paths


def _time_limit(env) -> int:
    """The episode length [steps] of a single env: a Formation env's ``plant.max_episode_steps``
    (its task's limit where it has none), else Gymnasium's ``spec.max_episode_steps``; 2000
    (Formation's default) where neither says."""
    from formation_env import MAX_EPISODE_STEPS

    source = _source(env)
    if source is not None:
        return source.spec.max_episode_steps or source.spec.config.task.max_episode_steps
    spec = getattr(env, "spec", None)
    return getattr(spec, "max_episode_steps", None) or MAX_EPISODE_STEPS


# --- fuel floor -------------------------------------------------------------------------------
def floor_ratios(episodes: list[Episode], metrics: list[dict], venv, seed: int,
                 cache=None) -> dict:
    """Each episode's fuel floor (:mod:`agents.optimal`, cached on disk per env seed; episode
    i is env seed ``seed + i``) and its delta-v / floor, written into ``metrics``
    (``delta_v_floor``, ``delta_v_floor_ratio``); returns the summary entries:
    ``delta_v_floor`` (mean floor [m/s]) and ``delta_v_floor_ratio`` (mean over the episodes of
    delta-v / floor), None where it cannot be computed (no ``opt`` extra, not a Formation env,
    an infeasible floor)."""
    out = {"delta_v_floor": None, "delta_v_floor_ratio": None}
    source = _source(venv)
    try:
        from agents import optimal

        optimal._require_cvxpy()
        if source is None:
            raise TypeError(f"{type(venv.unwrapped).__name__} is not a Formation env")
    except ImportError:
        print(f"  no fuel floor: it needs the opt extra (cvxpy, clarabel): {OPT_HINT}")
        return out
    except TypeError as err:
        print(f"  no fuel floor: {err}")
        return out
    config = source.spec.config
    n_steps = source.spec.max_episode_steps or config.task.max_episode_steps
    t0 = time.perf_counter()
    floors, ratios, solved = [], [], 0
    for i, (ep, m) in enumerate(zip(episodes, metrics)):
        # the start drawn from the episode's seed; the recorded one where the venv gave it (its
        # reset_infos: then states has T + 1 rows), so that a start that is not the seed's is
        # not given the seed's floor
        x0, target = optimal.episode_start(config, seed + i)
        if len(ep.states) == len(ep.t) + 1:
            x0 = ep.states[0]
        if ep.target_p is not None and ep.target_q is not None:
            target = np.r_[ep.target_p, ep.target_q]
        try:
            rec = optimal.episode_floor(config, seed + i, x0, target, n_steps, cache)
        except ValueError as err:  # a task the floor does not model (forces in body axes)
            print(f"  no fuel floor: {err}")
            return out
        floor, solved = rec["delta_v"], solved + (not rec["cached"])
        ratio = m["delta_v"] / floor if np.isfinite(floor) and floor > 0 else math.nan
        m["delta_v_floor"], m["delta_v_floor_ratio"] = floor, ratio
        floors.append(floor)
        ratios.append(ratio)
    floors, ratios = np.array(floors), np.array(ratios)
    if np.isfinite(floors).any():
        out["delta_v_floor"] = float(np.mean(floors[np.isfinite(floors)]))
    if np.isfinite(ratios).any():
        out["delta_v_floor_ratio"] = float(np.mean(ratios[np.isfinite(ratios)]))
    out["delta_v_floor_episodes"] = int(np.isfinite(ratios).sum())
    if solved:
        print(f"  fuel floor: solved {solved} episode(s) in {time.perf_counter() - t0:.0f} s "
              f"(cached in {optimal.cache_dir(cache)})")
    return out


# --- report -----------------------------------------------------------------------------------
def format_summary(name: str, s: dict, tail: float = 300.0) -> str:
    """A few lines of the main figures (``tail``: the window of the tail averages [s])."""

    def f(key, fmt="{:.3g}"):
        v = s.get(key, math.nan)
        return "n/a" if v is None or not np.isfinite(v) else fmt.format(v)

    return "\n".join(
        [
            f"{name}: {s.get('episodes', 0)} episodes, success {f('success_rate', '{:.0%}')} "
            f"(the env's is_success), terminated early {f('terminated', '{:.0%}')}",
            f"  final error   position {f('final_position_error')} m "
            f"(median {f('final_position_error_median')}), attitude "
            f"{f('final_attitude_error')} deg (median {f('final_attitude_error_median')})",
            f"  mean error    position {f('mean_position_error')} m, attitude "
            f"{f('mean_attitude_error')} deg; last {tail:g} s: {f('tail_position_error')} m, "
            f"{f('tail_attitude_error')} deg",
            f"  settling time {f('settling_time', '{:.0f}')} s (pose held within "
            f"{f('tolerance_position')} m / {f('tolerance_attitude')} deg to the end: "
            f"{f('settled_fraction', '{:.0%}')}), delta-v {f('delta_v')} m/s "
            f"(median {f('delta_v_median')}), return {f('return', '{:.1f}')}",
        ]
        + (
            [f"  fuel floor    {f('delta_v_floor')} m/s on average (the convex fuel-optimal "
             f"transfer, agents.optimal); delta-v / floor {f('delta_v_floor_ratio')} "
             f"(mean over {s.get('delta_v_floor_episodes', 0)} episodes)"]
            if "delta_v_floor_ratio" in s else []
        )
        + (
            [f"  formations    success {f('formation_success_rate', '{:.0%}')} (every follower "
             f"and no collision), collision rate {f('collision_rate', '{:.0%}')}"]
            if "formation_success_rate" in s else []
        )
    )


def _clean(d):
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


#: the program name in ``--help`` and the errors (``formation-evaluate`` passes its own)
PROG = "python -m agents.evaluate"

_EPILOG = """\
examples:
  {prog} logs/sac/Formation6DOF-v0_1 --episodes 20
  {prog} pd --episodes 50 --no-plots

Only load run folders you trust: loading a run unpickles the files in it (the SB3 model
zips, vecnormalize.pkl), and a pickle can run any code.
"""


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The flags of ``main``; ``prog``: the command named in the usage line (default
    ``python -m agents.evaluate``). Building it imports neither torch nor SB3."""
    prog = prog or PROG
    p = argparse.ArgumentParser(
        prog=prog,
        description="Evaluate a run folder of formation-train or a model-based controller on\n"
                    "N episodes: success rate, errors, settling time, delta-v and the fuel\n"
                    "floor, written to <out>/evaluation.yml with PNG figures.",
        epilog=_EPILOG.format(prog=prog),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("target",
                   help="a run folder written by formation-train (python train.py), or a "
                        "controller name: pd, smc, mpc (mpc needs the opt extra)")
    p.add_argument("--env", default=None,
                   help=f"env id (default: the run's, or {DEFAULT_ENV} for a controller)")
    p.add_argument(
        "--env-kwargs",
        nargs="*",
        default=None,
        metavar="KEY:VALUE",
        help="env keyword arguments (YAML values), merged over the run's section by section "
             "(default: none, the run's)",
    )
    p.add_argument("-n", "--episodes", type=int, default=20, metavar="N",
                   help=f"episodes, in [1, {MAX_EPISODES}], one env each (default: "
                        "%(default)s)")
    p.add_argument("--seed", type=int, default=1000,
                   help="seed of the first episode, >= 0; episode i has seed + i "
                        "(default: %(default)s)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default="auto",
                   help="VecEnv kind: auto (batched for Formation envs, else dummy), dummy, "
                        "subproc or batched (default: %(default)s)")
    p.add_argument("--load", default="best",
                   help="the run's model: best, final (or last), or a checkpoint step "
                        "(default: %(default)s)")
    p.add_argument("--stochastic", action="store_true",
                   help="sample the policy's actions (default: off, deterministic actions)")
    p.add_argument("--tail", type=float, default=300.0, metavar="SECONDS",
                   help="window of the tail averages [s], > 0 (default: %(default)g)")
    p.add_argument(
        "-o",
        "--out",
        type=Path,
        default=None,
        help="output folder (default: <run>/eval, or logs/eval/<controller>)",
    )
    p.add_argument("--prefix", default="",
                   help="prefix of the written file names, without / (e.g. sac_ for "
                        "docs/figures; default: none)")
    p.add_argument("--no-plots", action="store_true",
                   help="skip the PNG figures (default: off, the figures are written)")
    p.add_argument("--frames", type=int, default=0, metavar="K",
                   help=f"save K rgb_array render frames of one episode, K in [0, {MAX_FRAMES}] "
                        "(default: %(default)s, none)")
    p.add_argument("--device", default="cpu",
                   help="torch device of a run's model: cpu, cuda, cuda:N, mps or auto "
                        "(default: %(default)s)")
    p.add_argument("--no-floor", action="store_true",
                   help="skip the fuel floor and the delta-v / floor ratio (agents.optimal; "
                        "default: off, computed where the opt extra is installed)")
    p.add_argument("--floor-cache", type=Path, default=None,
                   help="folder of the cached fuel floors (default: $FORMATION_FLOOR_CACHE or "
                   "~/.cache/formation_env/floors)")
    return p


def _fail(message: str):
    """End the command with a one-line error (Python prints it to stderr, exit status 1)."""
    raise SystemExit(f"error: {message}")


def _is_folder_or_absent(path: Path) -> bool:
    return not path.exists() or path.is_dir()


def check_args(args: argparse.Namespace) -> None:
    """Every flag value in its range, else a one-line ``SystemExit`` naming the flag and what
    it allows. Checks only what needs no env (those come when the env is built)."""
    if not 1 <= args.episodes <= MAX_EPISODES:
        _fail(f"-n/--episodes must be an integer in [1, {MAX_EPISODES}], got {args.episodes}")
    if args.seed < 0:
        _fail(f"--seed must be an integer >= 0, got {args.seed}")
    if not (math.isfinite(args.tail) and args.tail > 0):
        _fail(f"--tail must be a number of seconds > 0, got {args.tail:g}")
    if not 0 <= args.frames <= MAX_FRAMES:
        _fail(f"--frames must be an integer in [0, {MAX_FRAMES}], got {args.frames}")
    load = str(args.load).strip()
    if load not in LOAD_NAMES and not (load.isdigit() and load.isascii()):
        _fail(f"--load must be {', '.join(LOAD_NAMES)} or a checkpoint step (an integer >= 0), "
              f"got {args.load!r}")
    if any(c in args.prefix for c in "/\\\0"):
        _fail(f"--prefix must be a file-name prefix (no /, \\ or NUL), got {args.prefix!r}")
    if args.out is not None and not _is_folder_or_absent(args.out):
        _fail(f"-o/--out must be a folder, {str(args.out)!r} is a file")
    if args.floor_cache is not None and not _is_folder_or_absent(args.floor_cache):
        _fail(f"--floor-cache must be a folder, {str(args.floor_cache)!r} is a file")
    _check_device(args.device)


def _check_device(device: str) -> None:
    """``--device``: auto or a torch device (torch is imported only for uncommon names)."""
    if device in ("auto", "cpu", "cuda", "mps") or re.fullmatch(r"cuda:\d+", device):
        return
    import torch

    try:
        torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        _fail(f"--device must be cpu, cuda, cuda:N, mps, auto or another torch device, "
              f"got {device!r}")


def _check_env_id(env_id: str, flag: str = "--env") -> None:
    """A registered Gymnasium id (its package imported first), else a one-line error."""
    import importlib

    import gymnasium as gym

    from agents.envs import import_env_package, is_multi

    if is_multi(env_id):  # not a Gymnasium env (agents.multi builds its VecEnv)
        return
    module, _, name = env_id.rpartition(":")
    try:
        import_env_package(env_id)
        if module:
            importlib.import_module(module)
        gym.spec(name)
    except (gym.error.Error, ImportError) as err:
        _fail(f"{flag} {env_id!r} is not a registered Gymnasium env: "
              f"{' '.join(str(err).split())}")


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _env_error(err: BaseException, env_id: str, cli_kwargs: dict, run_dir=None,
               env_flag: bool = False) -> str:
    """The one-line message of a failure to build the env: which flags (or the run's saved
    env kwargs) made it."""
    made = []
    if env_flag:
        made.append(f"--env {env_id}")
    if run_dir is not None:
        made.append(f"the env kwargs of {Path(run_dir) / 'args.yml'}")
    if cli_kwargs:
        made.append("--env-kwargs")
    where = " with ".join(made) if made else f"env {env_id}"
    if not env_flag and made:
        where += f" (env {env_id})"
    return f"{where}: {_one_line(err)}"


def _shapes(space):
    """The shape of a space, per key for a Dict space (what a model's input must match)."""
    spaces = getattr(space, "spaces", None)
    if isinstance(spaces, dict):
        return {k: _shapes(v) for k, v in spaces.items()}
    return getattr(space, "shape", None)


def _check_spaces(model, venv, env_id: str, path: Path) -> None:
    """The model's observation and action shapes are the env's, else a one-line error (SB3
    would fail at the first step with a traceback, VecNormalize with an AssertionError)."""
    for what in ("observation", "action"):
        ours = _shapes(getattr(venv, f"{what}_space"))
        theirs = _shapes(getattr(model, f"{what}_space"))
        if ours != theirs:
            venv.close()
            _fail(f"{path.name} does not fit env {env_id}: its {what} shape is {theirs}, the "
                  f"env's {ours} (--env and --env-kwargs must keep the run's spaces)")


#: what building the env raises for bad ids, kwargs or --vec-env (FieldError is a ValueError)
_ENV_ERRORS = (ValueError, TypeError, KeyError)


@dataclass
class _Target:
    """What ``main`` evaluates: the policy and its venv, and how to name and render it."""

    name: str
    policy: Any
    venv: Any
    out: Path
    env_id: str
    env_kwargs: dict
    policy_factory: Any  # env -> policy, for the rendered single env
    run_dir: Path | None = None
    obs_fn: Any = None  # raw observation -> the policy's (a run's VecNormalize)


def _controller_target(args, cli_kwargs) -> _Target:
    from agents import CONTROLLERS
    from agents.envs import is_formation

    env_id = args.env or DEFAULT_ENV
    _check_env_id(env_id)
    if not is_formation(env_id):
        _fail(f"--env {env_id!r}: the controllers ({', '.join(CONTROLLERS)}) need a Formation "
              "env")
    make = CONTROLLERS[args.target]
    if args.target == "mpc":
        try:
            make = make.load() if hasattr(make, "load") else make
            from agents import optimal

            optimal._require_cvxpy()
        except ImportError:
            _fail(f"the mpc controller needs the opt extra (cvxpy, clarabel): {OPT_HINT}")
    try:
        venv = make_venv(env_id, args.episodes, args.vec_env, args.seed, cli_kwargs)
    except _ENV_ERRORS as err:
        _fail(_env_error(err, env_id, cli_kwargs, env_flag=bool(args.env)))
    try:
        policy = make(venv)
    except _ENV_ERRORS as err:
        venv.close()
        _fail(f"{args.target} on {env_id}: {' '.join(str(err).split())}")
    return _Target(args.target, policy, venv, args.out or Path("logs") / "eval" / args.target,
                   env_id, cli_kwargs, make)


def _run_target(args, cli_kwargs) -> _Target:
    from agents import CONTROLLERS
    from agents.hyperparams import merge_env_kwargs
    from agents.residual import ResidualPolicy

    run_dir = Path(args.target)
    if not (run_dir / "args.yml").is_file():
        hint = ""
        if run_dir.is_file() and (run_dir.parent / "args.yml").is_file():
            hint = f"; give the run folder {str(run_dir.parent)!r} (and --load for the model)"
        _fail(f"{args.target!r} is neither a controller ({', '.join(CONTROLLERS)}) nor a run "
              f"folder (no args.yml){hint}")
    try:
        run_args, _ = read_run(run_dir)
    except ValueError as err:
        _fail(str(err))
    env_id = args.env or run_args["env"]
    _check_env_id(env_id, "--env" if args.env else f"{run_dir / 'args.yml'}: env")
    where = dict(run_dir=run_dir if run_args.get("env_kwargs") else None,
                 env_flag=bool(args.env))
    try:
        env_kwargs = merge_env_kwargs(run_args.get("env_kwargs"), cli_kwargs)
    except _ENV_ERRORS as err:
        _fail(_env_error(err, env_id, cli_kwargs, **where))
    residual = run_args.get("residual")

    def factory(vecnorm_path):
        try:
            return make_venv(env_id, args.episodes, args.vec_env, args.seed, env_kwargs,
                             normalize={} if vecnorm_path else None,
                             normalize_path=vecnorm_path, training=False, residual=residual)
        except AssertionError as err:  # VecNormalize.load: the statistics' shapes
            _fail(f"{Path(vecnorm_path).name} does not fit env {env_id}: {_one_line(err)} "
                  "(--env and --env-kwargs must keep the run's spaces)")
        except _ENV_ERRORS as err:
            _fail(_env_error(err, env_id, cli_kwargs, **where))

    try:
        model, venv, path = load_policy(run_dir, factory, args.load, args.device)
    except (ValueError, FileNotFoundError) as err:
        _fail(str(err))
    _check_spaces(model, venv, env_id, path)
    vecnorm = getattr(venv, "obs_rms", None) and venv

    def policy_factory(env):
        return ResidualPolicy(model, env, **residual) if residual else model

    return _Target(f"{run_args['algo']} {path.stem}", model, venv, args.out or run_dir / "eval",
                   env_id, env_kwargs, policy_factory, run_dir,
                   vecnorm.normalize_obs if vecnorm else None)


def _write_figures(args, target: _Target, summary, episodes, metrics) -> list[Path]:
    """The PNG figures (unless ``--no-plots``) and ``--frames``; the paths written."""
    out, name, written = target.out, target.name, []
    if not args.no_plots:
        best = int(np.argmax([m["return"] for m in metrics])) if metrics else 0
        if episodes:
            written += plot_trajectory(episodes[best], out, f"{name}, episode {best}",
                                       args.prefix)
        p = plot_errors(
            episodes, out, name, (summary["tolerance_position"], summary["tolerance_attitude"]),
            args.prefix,
        )
        written += [p] if p else []
        if target.run_dir is not None:
            p = plot_learning_curve(target.run_dir, out, args.prefix)
            written += [p] if p else []
    if args.frames > 0:
        try:
            written += render_frames(target.policy_factory, target.env_id, target.env_kwargs,
                                     args.seed, args.frames, out, target.obs_fn)
        except Exception as err:  # rendering is optional: report and go on
            print(f"  no frames: {type(err).__name__}: {err}")
    return written


def main(argv=None, prog: str | None = None) -> dict:
    """Evaluate the command line's target (``argv``: the flags, default ``sys.argv[1:]``;
    ``prog``: the command named in ``--help`` and the usage line); return the summary dict.
    Bad flags end in a one-line ``SystemExit("error: ...")`` (see :func:`check_args`), Ctrl-C
    during the episodes in ``SystemExit(130)`` with nothing written."""
    args = build_parser(prog).parse_args(argv)
    check_args(args)
    from agents import CONTROLLERS
    from agents.hyperparams import parse_key_values

    try:
        cli_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    except ValueError as err:
        _fail(" ".join(str(err).split()))
    make_target = _controller_target if args.target in CONTROLLERS else _run_target
    target = make_target(args, cli_kwargs)
    try:
        target.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        target.venv.close()
        _fail(f"-o/--out: cannot create the folder {str(target.out)!r}: "
              f"{err.strerror or type(err).__name__}")
    try:
        summary, episodes, metrics = evaluate(
            target.policy, target.venv, deterministic=not args.stochastic, tail=args.tail
        )
        if not args.no_floor:
            summary.update(floor_ratios(episodes, metrics, target.venv, args.seed,
                                        args.floor_cache))
    except KeyboardInterrupt:  # Ctrl-C: no traceback, like train.py
        print("\naborted: nothing written", file=sys.stderr, flush=True)
        raise SystemExit(130) from None
    finally:
        target.venv.close()
    summary["target"] = str(args.target)
    summary["env"] = target.env_id
    print(format_summary(target.name, summary, args.tail))
    path = target.out / f"{args.prefix}evaluation.yml"
    with open(path, "w") as f:
        yaml.safe_dump(
            {"summary": _clean(summary), "episodes": [_clean(m) for m in metrics]},
            f,
            sort_keys=False,
        )
    written = [path, *_write_figures(args, target, summary, episodes, metrics)]
    print(
        "  wrote "
        + ", ".join(str(p) for p in written[:4])
        + (f" and {len(written) - 4} more" if len(written) > 4 else "")
    )
    return summary


if __name__ == "__main__":
    main()
