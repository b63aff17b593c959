"""Running a policy (a trained model or a controller, anything with SB3's ``predict``) for N
episodes in one vector env, each env playing one episode, and the metrics of the episodes:
errors, settling time, delta-v, the fuel floor (:mod:`agents.optimal`) and the printed summary
(:mod:`agents.evaluate` is the command line over it)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: the hint where the ``opt`` extra (cvxpy, clarabel) is missing
OPT_HINT = 'pip install "formation-env[opt]" (in a source checkout: pip install -e ".[opt]")'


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
    # recorded only by run_episodes(..., record=True) (the 3-D replays of agents.replay), else
    # None; rows as in ``states``: the start, then the end of each step
    targets: np.ndarray | None = None  # (T + 1, 7) target pose (p_d [m] LVLH, q_d) per state
    start_errors: np.ndarray | None = None  # (2,) position [m], attitude [deg] errors at start
    delta_v_path: np.ndarray | None = None  # (T,) [m/s] delta-v spent by the end of each step
    inputs: np.ndarray | None = None  # (T, 6) commanded force [N], torque [N m] of each step
    #                                   (actuator axes, before actuator errors; None for a
    #                                   residual run, whose env gets more than ``actions``)


def _applied_input(venv, plant):
    """The map of the actions given to ``venv`` to the input [N, N m] its Formation envs apply
    (the plant's action map), or None where the envs get other actions (a residual run's
    controller adds its command) or there is no plant."""
    from agents.residual import ResidualVecEnv

    v = venv
    while v is not None:
        if isinstance(v, ResidualVecEnv):
            return None
        v = getattr(v, "venv", None)
    return None if plant is None else plant.input_of


def run_episodes(policy, venv, deterministic: bool = True, dt: float = 1.0,
                 record: bool = False) -> list[Episode]:
    """Play one episode in each env of the SB3 VecEnv ``venv`` with ``policy.predict``.

    ``record``: also record each step's target, delta-v so far and commanded input (the
    Episode's ``targets``, ``start_errors``, ``delta_v_path``, ``inputs``), what a replay
    draws; off by default, since it costs a copy per env and step."""
    n = venv.num_envs
    obs = venv.reset()
    # the innermost VecEnv's reset infos (a wrapper's own ``reset_infos`` are empty dicts)
    reset_infos = list(getattr(venv.unwrapped, "reset_infos", None) or [{} for _ in range(n)])
    source = _source(venv)
    plant = source() if source is not None else None
    input_of = _applied_input(venv, plant) if record else None
    rec = [_start_record(reset_infos[i] if i < len(reset_infos) else {}, record)
           for i in range(n)]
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
            _record_step(rec[i], infos[i], actions[i], rewards[i], record)
            if dones[i]:
                active[i] = False
                done_info[i] = infos[i]
    return [_episode(rec[i], done_info[i] or {}, dt, plant, i, record, input_of)
            for i in range(n)]


def _start_record(info: dict, record: bool) -> dict:
    """One env's record of its episode, begun with its reset ``info``: the start state (where
    the info has it) and, with ``record``, the start's target and errors."""
    r = {"s": [], "pe": [], "ae": [], "a": [], "r": [], "tg": [], "dv": [], "e0": None}
    if info.get("state") is not None:
        r["s"].append(np.asarray(info["state"], dtype=float))
    if record and "target" in info:
        r["tg"].append(np.array(info["target"], dtype=float))
        r["e0"] = np.array([_scalar(info, "position_error"), _scalar(info, "attitude_error")])
    return r


def _record_step(r: dict, info: dict, action, reward, record: bool) -> None:
    """Append one step (its ``info``, the policy's ``action`` and the ``reward``) to ``r``."""
    if "state" in info:
        r["s"].append(np.asarray(info["state"], dtype=float))
    r["pe"].append(_scalar(info, "position_error"))
    r["ae"].append(_scalar(info, "attitude_error"))
    r["a"].append(np.asarray(action, dtype=float))
    r["r"].append(float(reward))
    if record and "target" in info:
        r["tg"].append(np.array(info["target"], dtype=float))
        r["dv"].append(_scalar(info, "delta_v"))


def _episode(r: dict, info: dict, dt: float, plant, i: int, record: bool, input_of) -> Episode:
    """The Episode of env ``i``'s record ``r`` and its last ``info``."""
    steps = len(r["r"])
    return Episode(
        t=dt * np.arange(1, steps + 1),
        states=np.array(r["s"]) if r["s"] else np.zeros((0, 26)),
        position_error=np.array(r["pe"]),
        attitude_error=np.array(r["ae"]),
        actions=np.array(r["a"]),
        rewards=np.array(r["r"]),
        success=bool(info.get("is_success", False)),
        terminated=not info.get("TimeLimit.truncated", False),
        delta_v=_scalar(info, "delta_v"),
        target_p=None if plant is None else plant.target_p[i],
        target_q=None if plant is None else plant.target_q[i],
        final_info={k: v for k, v in info.items() if np.ndim(v) == 0},
        **(_recorded(r, input_of) if record else {}),
    )


def _recorded(r: dict, input_of) -> dict:
    """The Episode fields of ``run_episodes(record=True)`` from one env's record ``r`` (None
    where the env did not give them: no target in its infos, no reset info, no action map)."""
    steps = len(r["r"])
    whole = len(r["tg"]) == steps + 1
    return {
        "targets": np.array(r["tg"]) if whole else None,
        "start_errors": r["e0"] if whole else None,
        "delta_v_path": np.array(r["dv"]) if whole else None,
        "inputs": input_of(np.array(r["a"])) if input_of is not None and steps else None,
    }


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
    out.update(_intervals(metrics))
    return out


#: Figures of :func:`summarize` given with a 95 % bootstrap interval over the episodes
#: (``<key>_low``, ``<key>_high``; NaN with fewer than 2 episodes): (summary key, metric).
INTERVAL_KEYS = (("success_rate", "success"), ("delta_v", "delta_v"))


def _intervals(metrics: list[dict]) -> dict:
    """The bootstrap intervals of :data:`INTERVAL_KEYS`' means over the episodes
    (:func:`agents.stats.interval`, seeded: the same episodes give the same bounds)."""
    from agents import stats  # scipy.stats: not on the path of --help

    out = {}
    for key, metric in INTERVAL_KEYS:
        values = np.array([m[metric] for m in metrics], dtype=float)
        values = values[np.isfinite(values)]
        if len(values) == 0:
            continue
        est = stats.interval(values, "mean")
        out[f"{key}_low"], out[f"{key}_high"] = est.low, est.high
    return out


def success_tolerances(venv) -> tuple[float, float]:
    """(position [m], attitude [deg]) success tolerances of a Formation env (1 m, 1 deg else)."""
    source = _source(venv)
    if source is None:
        return 1.0, 1.0
    task = source.spec.config.task
    return float(task.success_position), float(task.success_attitude_deg)


def evaluate(policy, venv, deterministic=True, tail=300.0, record=False):
    """Run one episode per env of ``venv``; return (summary dict, episodes, per-episode list).
    ``record``: the episodes also hold what a replay draws (:func:`run_episodes`)."""
    source = _source(venv)
    dt = 1.0 if source is None else float(source.spec.dt)
    t0 = time.perf_counter()
    episodes = run_episodes(policy, venv, deterministic=deterministic, dt=dt, record=record)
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


def time_limit(env) -> int:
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

        optimal.require_cvxpy()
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
def _bounds(s: dict, key: str, fmt: str) -> str:
    """``"[lo, hi] "``: the 95 % interval of ``s[key]`` over the episodes, or ``""``."""
    lo, hi = s.get(f"{key}_low"), s.get(f"{key}_high")
    if lo is None or hi is None or not (np.isfinite(lo) and np.isfinite(hi)):
        return ""
    return f"[{fmt.format(lo)}, {fmt.format(hi)}] "


def format_summary(name: str, s: dict, tail: float = 300.0) -> str:
    """A few lines of the main figures (``tail``: the window of the tail averages [s])."""

    def f(key, fmt="{:.3g}"):
        v = s.get(key, math.nan)
        return "n/a" if v is None or not np.isfinite(v) else fmt.format(v)

    return "\n".join(
        [
            f"{name}: {s.get('episodes', 0)} episodes, success {f('success_rate', '{:.0%}')} "
            f"{_bounds(s, 'success_rate', '{:.0%}')}(the env's is_success), terminated early "
            f"{f('terminated', '{:.0%}')}",
            f"  final error   position {f('final_position_error')} m "
            f"(median {f('final_position_error_median')}), attitude "
            f"{f('final_attitude_error')} deg (median {f('final_attitude_error_median')})",
            f"  mean error    position {f('mean_position_error')} m, attitude "
            f"{f('mean_attitude_error')} deg; last {tail:g} s: {f('tail_position_error')} m, "
            f"{f('tail_attitude_error')} deg",
            f"  settling time {f('settling_time', '{:.0f}')} s (pose held within "
            f"{f('tolerance_position')} m / {f('tolerance_attitude')} deg to the end: "
            f"{f('settled_fraction', '{:.0%}')}), delta-v {f('delta_v')} m/s "
            f"{_bounds(s, 'delta_v', '{:.3g}')}"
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
