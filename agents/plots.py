"""The figures of an evaluation (matplotlib, Agg backend): the trajectory (seed Figs. 3 and 4),
the errors of every episode, the learning curve of a run folder (Monitor CSV, evaluations.npz)
and rendered frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.rollout import Episode, time_limit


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
    horizon = time_limit(env)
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
