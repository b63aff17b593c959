"""Uncoordinated PD+ per follower on FormationMulti6DOF (by default its crossing
reconfiguration): collision rate and success over N episodes, and one episode's trajectories
as a figure.

Each follower runs agents.controllers.PDPlusController (default gains) on its own pose error,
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

from agents.controllers import PDPlusController
from formation_env.dynamics import layout as L
from formation_env.multi import parallel_env

FIGURE = Path(__file__).resolve().parent.parent / "docs" / "figures" / "multi_crossing_pd.png"


class LearnedPolicy:
    """A train.py run's shared policy over the followers' observations."""

    def __init__(self, run_dir, which="best"):
        from agents.evaluate import load_policy, read_run

        self.env_kwargs = read_run(run_dir)[0].get("env_kwargs") or {}
        self.vecnorm = None

        def factory(vecnorm_path):
            if vecnorm_path is not None:
                import pickle

                with open(vecnorm_path, "rb") as f:
                    self.vecnorm = pickle.load(f)
            return None

        self.model, _, self.path = load_policy(run_dir, factory, which)

    def action(self, plant, obs):
        if self.vecnorm is not None:
            obs = self.vecnorm.normalize_obs(obs)
        return self.model.predict(obs, deterministic=True)[0]


class PDPolicy:
    """Uncoordinated PD+ per follower (``action(plant, obs)``, the observation unused)."""

    def __init__(self, env):
        self.ctrl = PDPlusController(env)

    def action(self, plant, obs):
        return self.ctrl.action(plant)


def run_episode(env, ctrl, seed):
    """One episode of ``ctrl`` (``action(plant, observations (n, obs_dim))`` -> (n, 6):
    :class:`PDPolicy` or :class:`LearnedPolicy`): (outcome dict, positions (steps + 1, n, 3)
    [m])."""
    obs, info = env.reset(seed=seed)
    path = [env.plant.state[:, L.P].copy()]
    min_sep = min(i["min_separation"] for i in info.values())
    while env.agents:
        o = np.stack([obs[a] for a in env.possible_agents])
        a = np.asarray(ctrl.action(env.plant, o), dtype=np.float32)
        obs, _, _, _, info = env.step(dict(zip(env.possible_agents, a)))
        path.append(env.plant.state[:, L.P].copy())
        min_sep = min(min_sep, *(i["min_separation"] for i in info.values()))
    collided = any(i["follower_collision"] for i in info.values())
    success = info[env.possible_agents[0]]["formation_success"]  # all followers, no collision
    causes = sorted({i["termination"] for i in info.values() if i["termination"]})
    return ({"collision": collided, "success": success, "steps": len(path) - 1,
             "min_separation": min_sep, "causes": causes}, np.array(path))


def plot(path, geom, outcome, out: Path, name="Uncoordinated PD+"):
    """Along-track / cross-track view of one episode's follower paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    for i in range(path.shape[1]):
        line, = ax.plot(path[:, i, 1], path[:, i, 2], label=f"follower_{i}")
        ax.plot(*geom.start[i, 1:], "o", color=line.get_color())
        ax.plot(*geom.target[i, 1:], "x", color=line.get_color(), ms=10)
    if outcome["collision"]:
        ax.plot(*path[-1, :, 1:].mean(0), "r*", ms=16, label="collision")
    ax.plot(0, 0, "ks", label="leader")
    ax.set_xlabel("along-track y [m] (LVLH)")
    ax.set_ylabel("cross-track z [m] (LVLH)")
    ax.set_title(f"{name} on the {geom.name} reconfiguration\n"
                 f"o start, x target; ended at step {outcome['steps']}"
                 f" ({', '.join(outcome['causes']) or 'time limit'})")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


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
