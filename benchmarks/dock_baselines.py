"""The docking task's baselines on held-out episodes: the classical controller
(agents.dock_controllers.DockingController) and the MPC (agents.dock_mpc.DockMPC), each
episode's delta-v against its fuel floor (agents.dock_fuel.episode_floor).

    python benchmarks/dock_baselines.py --episodes 20 --target lvlh

For each controller: the success rate, the constraint violations (keep_out, corridor, speed)
and other endings, the delta-v over the floor (median and IQR over the episodes that docked)
and the wall time per env step (controller and env together). Env seeds 100000 + i.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.dock_controllers import DockingController
from agents.dock_fuel import episode_floor
from agents.dock_mpc import DockMPC
from benchmarks.machine import describe
from formation_env.dock.envs import FormationDock6DOFEnv
from formation_env.task import docking as T

SEED0 = 100000


def run_episode(env, ctl, seed):
    """(info at the end, steps, wall seconds) of one episode."""
    obs, _ = env.reset(seed=seed)
    ctl.reset()
    t0 = time.perf_counter()
    steps = 0
    while True:
        action, _ = ctl.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        steps += 1
        if term or trunc:
            return info, steps, time.perf_counter() - t0


def summary(name, rows, floors):
    ok = [r for r in rows if r["info"]["is_success"]]
    viol = sum(1 for r in rows if any(v in r["info"]["termination"].split("+")
                                      for v in ("keep_out", "corridor", "speed")))
    other = sorted({r["info"]["termination"] or "truncated" for r in rows
                    if not r["info"]["is_success"]})
    ratio = np.array([r["info"]["delta_v"] / floors[r["seed"]] for r in ok])
    dv = np.array([r["info"]["delta_v"] for r in ok])
    per_step = sum(r["wall"] for r in rows) / max(1, sum(r["steps"] for r in rows))
    q = np.percentile(ratio, [25, 50, 75]) if len(ratio) else [np.nan] * 3
    print(f"{name:10s} docked {len(ok)}/{len(rows)}  violations {viol}  other endings "
          f"{other or '-'}  delta-v median {np.median(dv) if len(dv) else np.nan:.3f} m/s  "
          f"delta-v/floor median {q[1]:.2f} IQR [{q[0]:.2f}, {q[2]:.2f}]  "
          f"{per_step * 1e3:.1f} ms/step  steps median {np.median([r['steps'] for r in rows]):.0f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--target", choices=("lvlh", "inertial", "tumbling"), default="lvlh")
    ap.add_argument("--floor-points", type=int, default=6,
                    help="arrival steps of the floor's grid")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", UserWarning)  # cvxpy's 'may be inaccurate' notes
    print("command:", shlex.join([sys.executable, *sys.argv]))
    print("machine:", describe())
    env = FormationDock6DOFEnv(docking={"target_attitude": args.target})
    ctls = {"classical": DockingController(env), "mpc": DockMPC(env)}
    rows = {k: [] for k in ctls}
    floors, floor_s = {}, 0.0
    for i in range(args.episodes):
        seed = SEED0 + i
        env.reset(seed=seed)
        x0 = env.batch.x[0].copy()
        t0 = time.perf_counter()
        best, _, _ = episode_floor(x0, env.batch.dp, points=args.floor_points)
        floor_s += time.perf_counter() - t0
        floors[seed] = best.delta_v
        line = [f"seed {seed} range {float(T.norm(env.batch.port_state().delta)[0]):6.1f} m "
                f"floor {best.delta_v:.3f} m/s (arrival {best.n_arrive})"]
        for name, ctl in ctls.items():
            info, steps, wall = run_episode(env, ctl, seed)
            rows[name].append({"seed": seed, "info": info, "steps": steps, "wall": wall})
            line.append(f"{name} {'ok' if info['is_success'] else info['termination'] or 'trunc'}"
                        f" {info['delta_v']:.3f} in {steps}")
        print("  ".join(line), flush=True)
    print(f"floor: {floor_s / max(1, args.episodes):.1f} s per episode "
          f"({args.floor_points} arrival steps)")
    for name in ctls:
        summary(name, rows[name], floors)
    mpc = ctls["mpc"]
    print(f"mpc solves {mpc.stats['solves']}, failures {mpc.stats['failures']}, "
          f"solve time {mpc.stats['solve_s'] / max(1, args.episodes):.2f} s per episode")


if __name__ == "__main__":
    main()
