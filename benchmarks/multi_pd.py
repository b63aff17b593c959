"""Uncoordinated PD+ per follower on FormationMulti6DOF (by default its crossing
reconfiguration): collision rate and success over N episodes, and one episode's trajectories
as a figure.

The policies, the episode and the figure are :mod:`agents.multi_baselines`. Each follower runs
agents.controllers.PDPlusController (default gains) on its own pose error,
blind to the others. Success: every follower's single-env success (``info["is_success"]``)
at the episode's end, with no collision. A collision: two followers within 2 m (the episode
ends).

    python benchmarks/multi_pd.py [--episodes 100] [--formation crossing] [--followers N]
        [--figure PATH]
    python benchmarks/multi_pd.py --run logs/ppo/FormationMulti6DOF-v0_1 [--load best|final]

With ``--run`` it flies a policy trained by ``train.py --env FormationMulti6DOF-v0`` (one
shared policy, each follower acting on its own observation, deterministic actions, the run's
VecNormalize statistics) on the same episodes, with the run's env settings, beside PD+.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agents.multi_baselines import LearnedPolicy, PDPolicy, plot, run_episode
from formation_env.multi import parallel_env

FIGURE = Path(__file__).resolve().parent.parent / "docs" / "figures" / "multi_crossing_pd.png"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--followers", type=int, default=None, help="default: the preset's")
    ap.add_argument("--formation", default="crossing", help="triangle, tetrahedron, crossing")
    ap.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    ap.add_argument("--figure", type=Path, default=FIGURE,
                    help="the first episode's paths (with --run: only when given)")
    ap.add_argument("--run", type=Path, default=None, help="a train.py run to fly instead")
    ap.add_argument("--load", default="best", help="with --run: best, final or a step count")
    args = ap.parse_args(argv)
    kwargs = {"formation": args.formation, "n_followers": args.followers}
    if args.run is not None:
        ctrl = LearnedPolicy(args.run, args.load)
        kwargs = {**kwargs, **ctrl.env_kwargs}
        if args.followers is None:
            kwargs.pop("n_followers")
        name = f"{ctrl.model.__class__.__name__} ({ctrl.path.name}, shared by the followers)"
    env = parallel_env(**kwargs)
    if args.run is None:
        ctrl, name = PDPolicy(env), "PD+ per follower, no coordination"
    rows = []
    for i in range(args.episodes):
        outcome, path = run_episode(env, ctrl, args.seed + i)
        rows.append(outcome)
        if i == 0 and (args.run is None or args.figure != FIGURE):
            plot(path, env.geometry, outcome, args.figure,
                 "Uncoordinated PD+" if args.run is None else "Shared learned policy")
    n = len(rows)
    col = sum(r["collision"] for r in rows)
    ok = sum(r["success"] for r in rows)
    sep = np.array([r["min_separation"] for r in rows])
    print(f"{env.geometry.name} reconfiguration, {env.max_num_agents} followers, {name}, "
          f"{n} episodes (seeds {args.seed}..{args.seed + n - 1})")
    print("| controller | success (all followers) | collision rate | min separation [m] |")
    print("|---|---|---|---|")
    print(f"| {name} | {ok}/{n} = {ok / n:.0%} | {col}/{n} = "
          f"{col / n:.0%} | median {np.median(sep):.2f}, max {sep.max():.2f} |")
    if args.run is None or args.figure != FIGURE:
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
