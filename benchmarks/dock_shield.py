"""The docking task's run-time-assurance shield (formation_env/dock/shield.py): constraint
violations with and without it, how often and how much it changes the commands, and docking
success, for a random policy and the classical controller.

    python benchmarks/dock_shield.py [--episodes 1000] [--quick] [--target held|tumbling]
        [--envs 100] [--seed 0] [--random-start 21 30] [--random-steps 300]

Each policy flies the same N episodes (episode j reset with seed + j) twice, with the shield
off and on. The random policy draws uniform actions in [-1, 1] (seeded; the same draws in both
runs) and starts near the corridor (``--random-start``, a ``--random-steps`` time limit: far
starts would escape before reaching it); the classical controller
(agents.dock_controllers.DockingController) flies the task's default episodes (50-200 m, 2000
steps). The shielded run steps the vector env built without the shield, each action filtered by
``filter_commands`` on its batch first: the same bits as ``docking={"shield": True}``
(tests/dock/test_shield.py), with the shield's ``infeasible`` flag in reach.

Figures: violations (episodes ending in keep_out, corridor or speed), success (docked), the
intervention rate (share of steps whose force the shield changed), the mean correction
|F_safe - F_in| over those steps [N], the steps where no force met every constraint (the
shield braked), the mean episode length and the seconds the run took.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from machine import describe  # noqa: E402  (benchmarks/machine.py, beside this script)

import formation_env  # noqa: E402, F401  (registers the envs)
from agents.dock_controllers import DockingController  # noqa: E402
from formation_env.dock.shield import filter_commands  # noqa: E402
from formation_env.task import docking as T  # noqa: E402

TARGETS = {"held": "lvlh", "tumbling": "tumbling"}
VIOLATION_NAMES = {"keep_out", "corridor", "speed"}


def make_env(n, docking):
    return gym.make_vec("FormationDock6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        docking=docking, autoreset_mode="SameStep")


def run_round(env, policy, seed, shield):
    """Reset every env (env i with seed + i) and step until each has ended its first episode:
    the per-env tallies (a dict of arrays) of that episode."""
    n = env.num_envs
    env.reset(seed=seed)
    b = env.unwrapped.batch
    rng = np.random.default_rng(seed)
    alive = np.ones(n, dtype=bool)
    out = {"steps": np.zeros(n, int), "interventions": np.zeros(n, int),
           "correction": np.zeros(n), "infeasible": np.zeros(n, int),
           "termination": [""] * n, "success": np.zeros(n, bool)}
    while alive.any():
        if policy == "random":
            action = rng.uniform(-1.0, 1.0, (n, 6))
        else:
            action = policy.action(b)
        if shield:
            f = filter_commands(b.x, b.port_state(), b.applied(action), b.dp)
            action = f.applied  # the default action exponent 1: the applied command itself
            out["interventions"] += f.intervened & alive
            out["correction"] += np.where(alive, f.correction, 0.0)
            out["infeasible"] += f.infeasible & alive
        _, _, term, trunc, info = env.step(action)
        out["steps"] += alive
        done = (term | trunc) & alive
        for i in np.flatnonzero(done):
            out["termination"][i] = info["final_info"]["termination"][i]
            out["success"][i] = bool(info["final_info"]["is_success"][i])
        alive &= ~done
    return out


def evaluate(policy_name, docking, episodes, n_envs, seed, shield):
    """The tallies of ``episodes`` episodes (rounds of n_envs) of one policy."""
    env = make_env(min(n_envs, episodes), docking)
    policy = "random" if policy_name == "random" else DockingController(env)
    rows = []
    for start in range(0, episodes, env.num_envs):
        r = run_round(env, policy, seed + start, shield)
        k = min(env.num_envs, episodes - start)
        rows.append({key: v[:k] for key, v in r.items()})
    env.close()
    return {key: ([t for r in rows for t in r[key]] if key == "termination"
                  else np.concatenate([r[key] for r in rows])) for key in rows[0]}


def summary(c) -> dict:
    n = len(c["termination"])
    viol = [bool(set(t.split("+")) & VIOLATION_NAMES) for t in c["termination"]]
    steps = int(c["steps"].sum())
    inter = int(c["interventions"].sum())
    return {"episodes": n, "violations": int(sum(viol)), "success": int(c["success"].sum()),
            "steps": steps, "interventions": inter, "intervention_rate": inter / max(steps, 1),
            "mean_correction": float(c["correction"].sum()) / max(inter, 1),
            "infeasible": int(c["infeasible"].sum()), "mean_length": steps / max(n, 1),
            "reasons": Counter(t or ("docked" if s else "time limit")
                               for t, s in zip(c["termination"], c["success"], strict=True))}


def report(name, off, on, seconds):
    n = off["episodes"]
    print(f"\n{name}: {n} episodes")
    print(f"  violations  without shield {off['violations']:5d} ({off['violations'] / n:6.1%})   "
          f"with shield {on['violations']:5d} ({on['violations'] / n:6.1%})")
    print(f"  docked      without shield {off['success']:5d} ({off['success'] / n:6.1%})   "
          f"with shield {on['success']:5d} ({on['success'] / n:6.1%})")
    print(f"  shield: intervention rate {on['intervention_rate']:.3%} ({on['interventions']} of "
          f"{on['steps']} steps), "
          f"mean correction {on['mean_correction']:.3f} N, infeasible (braked) steps "
          f"{on['infeasible']}")
    print(f"  mean episode length: {off['mean_length']:.0f} steps without, "
          f"{on['mean_length']:.0f} with")
    print(f"  endings without shield: {dict(off['reasons'])}")
    print(f"  endings with shield:    {dict(on['reasons'])}")
    print(f"  time: {seconds[0]:.1f} s without, {seconds[1]:.1f} s with")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="a few episodes (8), a smoke test")
    ap.add_argument("--target", choices=sorted(TARGETS), default="held")
    ap.add_argument("--envs", type=int, default=100, help="episodes flown at once")
    ap.add_argument("--seed", type=int, default=0, help="episode j is reset with seed + j")
    ap.add_argument("--random-start", type=float, nargs=2, default=(21.0, 30.0),
                    metavar=("LOW", "HIGH"), help="the random policy's start range [m]")
    ap.add_argument("--random-steps", type=int, default=300,
                    help="the random policy's time limit [steps]")
    ap.add_argument("--policies", default="random,classical")
    args = ap.parse_args(argv)
    episodes = 8 if args.quick else args.episodes
    print("command: python " + " ".join(shlex.quote(a) for a in
                                         [sys.argv[0], *(sys.argv[1:] if argv is None else argv)]))
    print(f"machine: {describe()}")
    base = {"target_attitude": TARGETS[args.target]}
    settings = {"random": {**base, "start_range": list(args.random_start),
                           "max_episode_steps": args.random_steps},
                "classical": base}
    print(f"target: {args.target}; violations are {sorted(VIOLATION_NAMES)} "
          f"(reason bits {T.VIOLATIONS})")
    for name in args.policies.split(","):
        results, seconds = [], []
        for shield in (False, True):
            t0 = time.perf_counter()
            results.append(summary(evaluate(name, settings[name], episodes, args.envs,
                                            args.seed, shield)))
            seconds.append(time.perf_counter() - t0)
        label = ("random policy (uniform actions), docking=" if name == "random" else
                 "classical controller (DockingController), docking=") + str(settings[name])
        report(label, *results, seconds)


if __name__ == "__main__":
    main()
