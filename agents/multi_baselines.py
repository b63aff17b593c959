"""Baselines of FormationMulti6DOF (the PettingZoo parallel env,
:func:`formation_env.multi.parallel_env`): uncoordinated PD+ per follower (:class:`PDPolicy`),
a ``train.py --env FormationMulti6DOF-v0`` run's shared policy (:class:`LearnedPolicy`), one
episode of either (:func:`run_episode`) and its figure (:func:`plot`).

Each follower of :class:`PDPolicy` runs :class:`agents.controllers.PDPlusController` (default
gains) on its own pose error, blind to the others. ``benchmarks/multi_pd.py`` is the command
line over these (collision rate and success over N episodes).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.controllers import PDPlusController
from formation_env.dynamics import layout as L


class LearnedPolicy:
    """A train.py run's shared policy over the followers' observations."""

    def __init__(self, run_dir, which="best"):
        from agents.run_folder import load_policy, read_run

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
