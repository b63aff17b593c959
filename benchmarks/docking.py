"""The docking benchmark (issue 24): learned policies, the classical controller, the MPC and
the shield on held-out episodes of FormationDock6DOF-v0, one row each with the command that
made it.

    python benchmarks/docking.py --runs logs/sac/FormationDock6DOF-v0_1 ... [--episodes 100]
        [--target lvlh|inertial|tumbling] [--controllers dock,dock_mpc] [--shield-episodes 1000]
        [--floor]

Each run folder (written by ``python train.py --algo sac --env FormationDock6DOF-v0 --seed S``,
the command its row prints) is evaluated on ``--episodes`` held-out episodes (seeds 100000 +
i: never a training or training-evaluation seed, which are below 100000 for training seeds
below ~90000), deterministic actions, its best model. Per row: docking success, the
violations (keep-out, corridor, speed), collisions, time-outs, delta-v (mean and median),
delta-v over the episode's fuel floor (``--floor``: :mod:`agents.dock_fuel`, median and IQR)
and, with the shield on, its intervention rate. ``--shield-episodes N``: a random policy and
the first run's policy on N episodes each, with and without the shield.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.machine import describe
from formation_env.task import docking as T

HELD_OUT = 100_000


def make_venv(n, target, shield, seed=HELD_OUT, env_kwargs=None):
    """n envs (one SB3 VecEnv) of ``env_kwargs`` (a run's) with the target and shield set."""
    from formation_env.dock.envs import FormationDockSB3VecEnv

    kwargs = dict(env_kwargs or {})
    kwargs["docking"] = {**kwargs.get("docking", {}), "target_attitude": target,
                         "shield": shield}
    return FormationDockSB3VecEnv(n, seed=seed, **kwargs)


def load_run(run_dir: Path, n, target, shield, which="best"):
    """(policy, the VecEnv to step: the run's env, VecNormalize over it when the run
    normalised, the run's command)."""
    import yaml
    from stable_baselines3.common.vec_env import VecNormalize

    from agents import ALGOS
    from agents.envs import quiet_load

    args = yaml.safe_load((run_dir / "args.yml").read_text())
    venv = make_venv(n, target, shield, env_kwargs=args.get("env_kwargs"))
    config = yaml.safe_load((run_dir / "config.yml").read_text()) or {}
    residual = config.get("residual")
    if residual:  # the action is a correction to a controller's (agents.residual)
        from agents.residual import ResidualVecEnv

        venv = ResidualVecEnv(venv, **residual)
    algo = args["algo"]
    stem = "best_model" if which == "best" else args["env"]
    with quiet_load():
        model = ALGOS[algo].load(run_dir / f"{stem}.zip", device="cpu")
    stats = run_dir / ("best_model_vecnormalize.pkl" if which == "best" else "vecnormalize.pkl")
    if stats.is_file():
        venv = VecNormalize.load(str(stats), venv)
        venv.training, venv.norm_reward = False, False
    command = f"python train.py --algo {algo} --env {args['env']} --seed {args['seed']}"
    for param in args.get("hyperparams") or []:
        command += f" -params {shlex.quote(param)}"
    docking = (args.get("env_kwargs") or {}).get("docking", {})
    extra = {k: v for k, v in docking.items() if k != "target_attitude"}
    if docking.get("target_attitude", "lvlh") != "lvlh" or extra:
        flow = ", ".join(f"{k}: {v}" for k, v in docking.items())
        command += f" --env-kwargs {shlex.quote('docking:{' + flow + '}')}"
    return model, venv, command


class RandomPolicy:
    def __init__(self, n, seed=0):
        self.rng, self.n = np.random.default_rng(seed), n

    def predict(self, obs, deterministic=True):
        return self.rng.uniform(-1, 1, (self.n, 6)).astype(np.float32), None


def run(policy, venv, n):
    """One episode per env (the first of each): a list of final infos, and the share of the
    steps the shield changed."""
    obs = venv.reset()
    finals = [None] * n
    steps = changed = 0
    t0 = time.perf_counter()
    while any(f is None for f in finals):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, done, infos = venv.step(action)
        for i, info in enumerate(infos):
            if finals[i] is None:
                steps += 1
                changed += bool(info.get("shield_intervened", False))
                if done[i]:
                    finals[i] = info
    return finals, changed / max(steps, 1), (time.perf_counter() - t0) / max(steps, 1)


class OwnFloors:
    """The floor at each episode's own arrival step (:func:`agents.dock_fuel.floor_at`): the
    least delta-v of any policy that docks at the same step, a fairer yardstick of a policy
    than the floor over all arrival times (which is the slowest arrival's). One LTV model per
    episode, kept for every policy."""

    def __init__(self, n, target):
        venv = make_venv(n, target, False)
        venv.reset()
        self.batch, self.models = venv.batch, {}

    def __call__(self, finals):
        from agents.dock_fuel import dock_model, floor_at

        b, out = self.batch, np.full(len(finals), np.nan)
        for i, f in enumerate(finals):
            if not f["is_success"]:
                continue
            steps = int(f["episode"]["l"])
            x0 = b.x[i].copy()
            model = self.models.get(i)
            if model is None or model.n_steps < steps:
                model = self.models[i] = dock_model(x0, b.dp, b.dp.limit)
            out[i] = floor_at(model, x0, steps, b.dp).delta_v
        return out


def row(name, finals, changed, per_step, floors=None, own=None):
    n = len(finals)
    codes = [_code(f["termination"]) for f in finals]
    ok = np.array([f["is_success"] for f in finals])
    dv = np.array([f["delta_v"] for f in finals])
    viol = sum(bool(c & T.VIOLATIONS) for c in codes)
    out = {"policy": name, "episodes": n, "success": ok.mean(),
           "violations": viol / n, "keep_out": sum(bool(c & T.KEEP_OUT) for c in codes) / n,
           "corridor": sum(bool(c & T.CORRIDOR) for c in codes) / n,
           "speed": sum(bool(c & T.SPEED) for c in codes) / n,
           "collision": sum(bool(c & T.COLLISION) for c in codes) / n,
           "timeout": sum(not f["is_success"] and not f["termination"] for f in finals) / n,
           "dv_mean": dv.mean(), "dv_median": np.median(dv), "shield_rate": changed,
           "us_per_step": per_step * 1e6}
    if floors is not None:
        ratio = dv[ok] / floors[ok] if ok.any() else np.array([np.nan])
        out.update(ratio_median=np.median(ratio), ratio_q1=np.percentile(ratio, 25),
                   ratio_q3=np.percentile(ratio, 75))
    if own is not None:
        f_own = own(finals)
        ratio = dv[ok] / f_own[ok] if ok.any() else np.array([np.nan])
        out.update(own_median=np.nanmedian(ratio), own_q1=np.nanpercentile(ratio, 25),
                   own_q3=np.nanpercentile(ratio, 75))
    return out


def _code(names: str) -> int:
    return sum(bit for bit, name in T.REASONS.items() if name in names.split("+"))


def fmt(r):
    s = (f"{r['policy']:<44s} {r['episodes']:>5d} {100 * r['success']:6.1f} % "
         f"viol {100 * r['violations']:5.1f} % (ko {100 * r['keep_out']:.1f} corr "
         f"{100 * r['corridor']:.1f} spd {100 * r['speed']:.1f}) coll {100 * r['collision']:4.1f}"
         f" % t/o {100 * r['timeout']:4.1f} % dv {r['dv_mean']:6.2f} ({r['dv_median']:.2f})")
    if "ratio_median" in r:
        s += f" dv/floor {r['ratio_median']:.2f} [{r['ratio_q1']:.2f}, {r['ratio_q3']:.2f}]"
    if "own_median" in r:
        s += (f" dv/floor(own arrival) {r['own_median']:.2f} [{r['own_q1']:.2f}, "
              f"{r['own_q3']:.2f}]")
    if r["shield_rate"]:
        s += f" shield {100 * r['shield_rate']:.1f} % of steps"
    return s


def floors_of(n, target, cache: Path | None = None):
    """Each held-out episode's fuel floor [m/s] (:func:`agents.dock_fuel.episode_floor`, the
    best of its arrival grid): a lower bound of any policy's delta-v on it. ``cache``: a .npy
    file of the floors (read when it holds at least n of them, written otherwise)."""
    from agents.dock_fuel import episode_floor

    if cache is not None and cache.is_file():
        floors = np.load(cache)
        if len(floors) >= n:
            return floors[:n]
    venv = make_venv(n, target, False)
    venv.reset()
    b = venv.batch
    floors = np.array([episode_floor(b.x[i].copy(), b.dp)[0].delta_v for i in range(n)])
    if cache is not None:
        np.save(cache, floors)
    return floors


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", nargs="*", default=[], type=Path)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--target", default="lvlh", choices=("lvlh", "inertial", "tumbling"))
    p.add_argument("--controllers", default="dock",
                   help="comma-separated controllers of agents.CONTROLLERS (dock, dock_mpc)")
    p.add_argument("--shield-episodes", type=int, default=0)
    p.add_argument("--floor", action="store_true",
                   help="delta-v over each episode's fuel floor (needs the opt extra)")
    p.add_argument("--own-floor", action="store_true",
                   help="also delta-v over the floor at each episode's own arrival step")
    p.add_argument("--floor-cache", type=Path, default=None,
                   help="a .npy file of the episodes' floors (reused when present)")
    a = p.parse_args(argv)
    print(f"$ python benchmarks/docking.py {' '.join(sys.argv[1:] if argv is None else argv)}")
    print(f"machine: {describe()}; held-out seeds {HELD_OUT}..{HELD_OUT + a.episodes - 1}, "
          f"target {a.target}")
    n = a.episodes
    floors = floors_of(n, a.target, a.floor_cache) if a.floor else None
    if floors is not None:
        print(f"fuel floor: mean {floors.mean():.3f} m/s, median {np.median(floors):.3f}, "
              f"range [{floors.min():.3f}, {floors.max():.3f}]")
    own = OwnFloors(n, a.target) if a.own_floor else None
    rows = []
    for run_dir in a.runs:
        model, venv, command = load_run(run_dir, n, a.target, False)
        rows.append(row(f"{command.split(' --env')[0]} ({run_dir.name})", *run(model, venv, n),
                        floors, own))
        print(fmt(rows[-1]), f"\n    command: {command}")
    from agents import CONTROLLERS

    for name in filter(None, a.controllers.split(",")):
        venv = make_venv(n, a.target, False)
        rows.append(row(f"controller {name}", *run(CONTROLLERS[name](venv), venv, n), floors,
                        own))
        print(fmt(rows[-1]), f"\n    command: python benchmarks/docking.py --controllers {name}")
    if a.shield_episodes:
        shield_rows(a, rows)
    return rows


def shield_rows(a, rows):
    m = a.shield_episodes
    for shield in (False, True):
        venv = make_venv(m, a.target, shield)
        rows.append(row(f"random policy, shield {'on' if shield else 'off'}",
                        *run(RandomPolicy(m), venv, m)))
        print(fmt(rows[-1]))
        if a.runs:
            model, venv, command = load_run(a.runs[0], m, a.target, shield)
            rows.append(row(f"{a.runs[0].name}, shield {'on' if shield else 'off'}",
                            *run(model, venv, m)))
            print(fmt(rows[-1]), f"\n    command: {command}")


if __name__ == "__main__":
    main()
