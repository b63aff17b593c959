"""The fuel scenario's return ranks the fuel-optimal transfer first: the return, term by term, of
the fuel floor's forces and of PD+ and MPC on the episodes of the ``fuel`` scenario.
``python benchmarks/fuel_task.py --episodes 3``

Needs the ``opt`` extra. Per episode (env seed ``--seed`` + i) it runs, in the ``fuel``
scenario (configs/envs/fuel.yml):

* ``floor``: agents/optimal.py's optimal forces (with a 1 % margin on the tolerances, so that
  the linearisation error does not fail the success test), open loop, the attitude held by the
  PD+ attitude law (torque costs no delta-v);
* ``pd``: the PD+ controller of agents/controllers.py;
* ``mpc``: the MPC baseline of agents/mpc.py (``--mpc``; slower);

and prints, as markdown, the undiscounted return, its parts (fuel, hold bonus, guidance,
position, attitude) and the success and delta-v of each.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402

import formation_env  # noqa: E402,F401
from agents import optimal  # noqa: E402
from agents.controllers import PDPlusController  # noqa: E402
from formation_env.config import make_config  # noqa: E402

#: The reported parts of the return: name -> the info reward terms it sums.
PARTS = {"fuel": ("reward_ctrl",), "position+hold": ("reward_position", "reward_position_fine"),
         "guidance": ("reward_velocity", "reward_rate"),
         "attitude": ("reward_attitude", "reward_attitude_fine"), "terminal": ("reward_terminal",)}
#: The margin on the floor's tolerances (see agents/optimal.py: 1 % costs 0.05 % more delta-v).
MARGIN = 0.99


def run(env, seed, act):
    """Run one episode with ``act(env, k)`` -> action; the sums of the reward parts, success,
    delta-v."""
    env.reset(seed=seed)
    sums = dict.fromkeys(PARTS, 0.0)
    ret, k, done = 0.0, 0, False
    while not done:
        _, r, terminated, truncated, info = env.step(act(env, k))
        ret += r
        for name, keys in PARTS.items():
            sums[name] += sum(info[key] for key in keys)
        k += 1
        done = terminated or truncated
    return {"return": ret, **sums, "success": info["is_success"], "delta_v": info["delta_v"]}


def floor_policy(cfg, seed):
    x0, tg = optimal.episode_start(cfg, seed)
    sol, _, _ = optimal.fuel_floor(cfg, x0, tg, tol_scale=MARGIN)
    holder = {}

    def act(env, k):
        if "pd" not in holder:
            holder["pd"] = PDPlusController(env)
        pd = holder["pd"]
        scale = env.unwrapped.plant.action_scale
        torque = pd.input(pd.plant())[0, 3:]
        return np.r_[sol.forces[k] / scale[:3], np.clip(torque / scale[3:], -1, 1)]

    return act, sol.delta_v


def pd_policy(env):
    pd = PDPlusController(env)
    return lambda env, k: pd.action(pd.plant())[0]


def mpc_policy(env):
    from agents.mpc import MPCController

    mpc = MPCController(env)
    return lambda env, k: mpc.predict(None)[0][0]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--mpc", action="store_true", help="also run the MPC baseline")
    args = p.parse_args(argv)
    cfg = make_config("fuel")
    env = gym.make("Formation6DOF-v0", scenario=cfg)
    cols = ["return", *PARTS, "success", "delta_v"]
    lines = ["| seed | policy | floor [m/s] | " + " | ".join(cols) + " |",
             "|---" * (len(cols) + 3) + "|"]
    for i in range(args.episodes):
        seed = args.seed + i
        act, floor = floor_policy(cfg, seed)
        policies = {"floor": act, "pd": pd_policy(env)}
        if args.mpc:
            policies["mpc"] = mpc_policy(env)
        for name, policy in policies.items():
            out = run(env, seed, policy)
            cells = [f"{out[c]:.2f}" if c != "success" else str(out[c]) for c in cols]
            cells[-1] = f"{out['delta_v']:.3f}"
            lines.append(f"| {seed} | {name} | {floor:.3f} | " + " | ".join(cells) + " |")
        print("\n".join(lines[-len(policies):]) if i else "\n".join(lines), flush=True)
    env.close()


if __name__ == "__main__":
    main()
