"""The fuel floor of the default task and the checks of agents.optimal.
``python benchmarks/fuel_floor.py``

Needs the ``opt`` extra (``pip install -c constraints.txt -e ".[opt]"``). Prints, as markdown:

1. the floor [m/s] of the episodes of env seeds ``--seed`` .. ``--seed + --episodes - 1``
   (the evaluation's episodes; cached like ``agents.evaluate``'s) and their mean;
2. ``--sweep K``: the floor at K start anomalies evenly spaced in [0, 360) deg from the nominal
   start (no noise), with the pose held over the last 300 s and, for comparison, from 600 s on;
3. ``--convergence``: the floor of the first episode under a coarser zero-order hold (one force
   per 20, 10, 5, 2, 1 s; nested, so it can only fall as the hold is refined);
4. ``--cw``: on a circular leader without perturbations, an out-of-plane relocation against
   the Clohessy-Wiltshire closed form n z_f (one impulse a quarter period before the end);
5. ``--replay``: the first episode's optimal forces open loop in the nonlinear env (J2, drag):
   how far it lands from the tolerances, and with a 1 % margin.

Examples::

    python benchmarks/fuel_floor.py --episodes 10 --convergence --cw --replay
    python benchmarks/fuel_floor.py --episodes 0 --sweep 24
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents import optimal  # noqa: E402
from formation_env.config import make_config  # noqa: E402


def seeds_table(cfg, seed, n, cache):
    rows = optimal.floors(cfg, range(seed, seed + n), cache=cache)
    lines = ["| env seed | floor [m/s] | solve [s] |", "|---|---|---|"]
    lines += [f"| {r['seed']} | {r['delta_v']:.4f} | "
              f"{'cached' if r['cached'] else format(r['solve_s'], '.1f')} |" for r in rows]
    dv = np.array([r["delta_v"] for r in rows])
    lines.append(f"| mean of {n} | {np.nanmean(dv):.4f} | |")
    return lines


def sweep_table(k):
    lines = ["| start anomaly [deg] | floor, hold last 300 s [m/s] | hold from 600 s [m/s] |",
             "|---|---|---|"]
    a, b = [], []
    for nu in np.arange(k) * 360.0 / k:
        cfg = make_config("default", orbit={"true_anomaly_deg": [nu, nu]},
                          task={"start_position_noise": 0.0, "start_velocity_noise": 0.0})
        x0, tg = optimal.episode_start(cfg, 0)
        model = optimal.model_for(cfg, x0)
        a.append(optimal.solve_transfer(model, optimal.Transfer.from_config(cfg, x0, tg)).delta_v)
        b.append(optimal.solve_transfer(
            model, optimal.Transfer.from_config(cfg, x0, tg, hold_time=1400.0)).delta_v)
        lines.append(f"| {nu:.0f} | {a[-1]:.4f} | {b[-1]:.4f} |")
    lines.append(f"| mean | {np.mean(a):.4f} | {np.mean(b):.4f} |")
    return lines


def convergence_table(cfg, seed):
    x0, tg = optimal.episode_start(cfg, seed)
    model = optimal.model_for(cfg, x0)
    tr = optimal.Transfer.from_config(cfg, x0, tg)
    sols = {b: optimal.solve_transfer(model, tr, block=b) for b in (20, 10, 5, 2, 1)}
    ref = sols[1].delta_v
    lines = [f"env seed {seed}: one force per block of B steps (1 s each)", "",
             "| B [s] | floor [m/s] | / 1 s floor - 1 | solve [s] |", "|---|---|---|---|"]
    lines += [f"| {b} | {s.delta_v:.5f} | {s.delta_v / ref - 1:.2e} | {s.solve_s:.1f} |"
              for b, s in sols.items()]
    return lines


def cw_lines(z_f=20.0, r=6500e3, n_steps=1400):
    cfg = make_config("default", orbit={"eccentricity": 0.0, "perigee_radius": r},
                      perturbations={"j2": False, "drag": False})
    x0, _ = optimal.episode_start(cfg, 0)
    model = optimal.model_for(cfg, x0, n_steps)
    n = math.sqrt(cfg.scenario.model_params().mu / r**3)
    tr = optimal.Transfer(x0=np.array([0, -10.0, 0, 0, 0, 0]), p_d=np.array([0, -10.0, z_f]),
                          n_steps=n_steps, hold_steps=1, tol_p=1e-6, tol_v=1e-9,
                          max_force=np.full(3, cfg.scenario.actuators.max_force))
    sol = optimal.solve_transfer(model, tr)
    burn = np.flatnonzero(np.linalg.norm(sol.forces, axis=1) > 1e-3)
    return [f"circular leader r = {r / 1e3:.0f} km (n = {n:.6e} rad/s), J2 and drag off; rest "
            f"at 10 m behind to {z_f:g} m out of plane in {n_steps} s:",
            f"floor {sol.delta_v:.9f} m/s, closed form n z_f = {n * z_f:.9f} m/s "
            f"(ratio - 1 = {sol.delta_v / (n * z_f) - 1:.2e}); burn over steps "
            f"{burn.min()}-{burn.max()}, the impulse's time T - pi / (2 n) = "
            f"{n_steps - math.pi / (2 * n):.1f} s"]


def replay_lines(cfg, seed):
    x0, tg = optimal.episode_start(cfg, seed)
    model = optimal.model_for(cfg, x0)
    tr = optimal.Transfer.from_config(cfg, x0, tg)
    lines = [f"env seed {seed}, optimal forces open loop in the nonlinear env (attitude: PD+):",
             "", "| margin | floor [m/s] | env delta-v | success | max pos. err. in the hold "
             "[m] | max speed in the hold [m/s] |", "|---|---|---|---|---|---|"]
    for scale in (1.0, 0.99):
        sol = optimal.solve_transfer(model, tr, tol_scale=scale)
        out = optimal.replay(cfg, seed, sol.forces)
        lines.append(f"| {1 - scale:.0%} | {sol.delta_v:.5f} | {out['delta_v']:.5f} | "
                     f"{out['success']} | {out['max_position_error']:.6f} | "
                     f"{out['max_speed']:.9f} |")
    return lines


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seed", type=int, default=1000, help="env seed of the first episode")
    p.add_argument("-n", "--episodes", type=int, default=10)
    p.add_argument("--sweep", type=int, default=0, help="start anomalies of the sweep (0: none)")
    p.add_argument("--convergence", action="store_true")
    p.add_argument("--cw", action="store_true")
    p.add_argument("--replay", action="store_true")
    p.add_argument("--cache", type=Path, default=None, help="floor cache folder")
    args = p.parse_args(argv)
    cfg = make_config("default")
    t0 = time.perf_counter()
    out = []
    if args.episodes:
        out += ["## Floor per episode", "", *seeds_table(cfg, args.seed, args.episodes,
                                                        args.cache), ""]
    if args.sweep:
        out += ["## Floor over the start anomaly", "", *sweep_table(args.sweep), ""]
    if args.convergence:
        out += ["## Convergence", "", *convergence_table(cfg, args.seed), ""]
    if args.cw:
        out += ["## Clohessy-Wiltshire check", "", *cw_lines(), ""]
    if args.replay:
        out += ["## Open-loop replay", "", *replay_lines(cfg, args.seed), ""]
    out.append(f"({time.perf_counter() - t0:.0f} s)")
    print("\n".join(out))


if __name__ == "__main__":
    main()
