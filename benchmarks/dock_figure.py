"""The docs' docking figure (docs/figures/docking.png): one episode of the classical
corridor-following controller on a held and on a tumbling target, seen from the target body
(the 3-D path of the chaser's port with the corridor and the keep-out sphere), and the port
errors over time.

    python benchmarks/dock_figure.py [--seed 100000] [--out docs/figures/docking.png]

Prints the two episodes' outcomes and the machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.dock_controllers import DockingController
from benchmarks.machine import describe
from formation_env.dock.envs import FormationDock6DOFEnv


def episode(mode: str, seed: int):
    """One classical-controller episode: (port offsets (T, 3) target body, times, errors dict,
    the last info, the env)."""
    env = FormationDock6DOFEnv(docking={"target_attitude": mode})
    ctl = DockingController(env)
    obs, info = env.reset(seed=seed)
    path, rows = [env.batch.port_state().delta[0].copy()], [info]
    while True:
        obs, _, term, trunc, info = env.step(ctl.predict(obs)[0])
        path.append(env.batch.port_state().delta[0].copy())
        rows.append(info)
        if term or trunc:
            break
    t = np.arange(len(rows)) * env.batch.dp.dt
    errors = {k: np.array([r[k] for r in rows]) for k in
              ("range", "lateral", "closing_speed", "attitude_error", "rate_error")}
    return np.array(path), t, errors, info, env


def _corridor(ax, g, color="tab:green"):
    """The corridor frustum and the keep-out sphere, port-relative coordinates."""
    e1 = np.cross(g.a_t, [1.0, 0.0, 0.0] if abs(g.a_t[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(g.a_t, e1)
    s, phi = np.meshgrid(np.linspace(0, g.corridor_range, 12), np.linspace(0, 2 * np.pi, 30))
    r = g.gate_lateral + s * g.tan_c
    pts = [s * g.a_t[k] + r * (np.cos(phi) * e1[k] + np.sin(phi) * e2[k]) for k in range(3)]
    ax.plot_wireframe(*pts, color=color, lw=0.3, alpha=0.6)
    if g.keep_out > 0:
        u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, np.pi, 12))
        c = -g.r_t
        ax.plot_wireframe(c[0] + g.keep_out * np.cos(u) * np.sin(v),
                          c[1] + g.keep_out * np.sin(u) * np.sin(v),
                          c[2] + g.keep_out * np.cos(v), color="tab:red", lw=0.3, alpha=0.4)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=100000)
    parser.add_argument("--out", default="docs/figures/docking.png")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 8.5))
    for row, mode in enumerate(("lvlh", "tumbling")):
        path, t, err, info, env = episode(mode, args.seed)
        g = env.batch.dp.geometry
        outcome = "docked" if info["is_success"] else info["termination"] or "time limit"
        lateral, speed = info.get("contact_lateral", np.nan), info.get("contact_speed", np.nan)
        print(f"{mode:9s} seed {args.seed}: {outcome} at t = {t[-1]:.0f} s, delta-v "
              f"{info['delta_v']:.2f} m/s, contact lateral {lateral:.3f} m, speed {speed:.3f} m/s")
        ax = fig.add_subplot(2, 3, 3 * row + 1, projection="3d")
        _corridor(ax, g)
        ax.plot(*path.T, color="tab:blue", lw=1.2)
        ax.scatter(*path[0], color="k", s=12)
        box = np.vstack([path, np.zeros(3)])
        mid = 0.5 * (box.max(0) + box.min(0))
        half = 0.55 * (box.max(0) - box.min(0)).max()
        for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid, strict=True):
            setter(m - half, m + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_title(f"{mode} target: {outcome} (target body axes, m)", fontsize=9)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("z")
        a1 = fig.add_subplot(2, 3, 3 * row + 2)
        a1.semilogy(t, np.maximum(err["range"], 1e-3), label="range [m]")
        a1.semilogy(t, np.maximum(err["lateral"], 1e-3), label="lateral [m]")
        a1.semilogy(t, np.maximum(np.abs(err["closing_speed"]), 1e-4), label="|closing| [m/s]")
        a1.axhline(g.corridor_range, color="tab:green", ls=":", lw=0.8)
        a1.legend(fontsize=8)
        a1.set_xlabel("t [s]")
        a2 = fig.add_subplot(2, 3, 3 * row + 3)
        a2.semilogy(t, np.maximum(err["attitude_error"], 1e-6), label="attitude error [deg]")
        a2.semilogy(t, np.maximum(err["rate_error"], 1e-6), label="|w_r| [deg/s]")
        a2.axhline(np.degrees(g.gate_attitude), color="k", ls=":", lw=0.8)
        a2.legend(fontsize=8)
        a2.set_xlabel("t [s]")
    fig.suptitle("FormationDock6DOF-v0, classical corridor-following controller "
                 "(benchmarks/dock_figure.py)", fontsize=10)
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}; machine: {describe()}")


if __name__ == "__main__":
    main()
