"""The model-mismatch ladder: a policy trained on one rung of model fidelity, flown on every rung.
``python benchmarks/ladder.py``

The rungs, each one step up from the one before (``RUNGS``; every rung is ``Formation6DOF-v0``
with the env keyword arguments shown, the default task's start, target and success test):

0. ``cw``: circular leader orbit (e = 0 at the default's 6621 km), no J2, no drag, no
   gravity-gradient torque, ideal sensors and actuators: the Clohessy-Wiltshire regime
   (the model is still the nonlinear one; at 100 m its difference from CW is small);
1. ``elliptic``: the default's e = 0.2 orbit;
2. ``j2``: J2 on both spacecraft and the gravity-gradient torque;
3. ``drag``: drag on both spacecraft: the default task, exactly;
4. ``free_leader``: the leader's attitude a torque-driven rigid body (``leader_attitude:
   rigid``) instead of held on LVLH, so the target pose (relative to the leader's body) moves;
5. ``realistic``: the ``realistic`` scenario's navigation errors (noise, bias, one-step delay),
   on-off thrusters with magnitude error and misalignment, torque noise and the dispersion of the
   follower's mass, inertia, centre of pressure and drag coefficient, on top of rung 4.

Why not the literal "J2 and drag with a Keplerian leader, then a free leader" order: with the
seed's controlled leader (``leader_mode: controlled``, held on its Keplerian orbit) the follower
must cancel its full J2 acceleration (about 0.014 m/s^2 at 250 km: 1.4 N on 100 kg) with 0.5 N
per axis; PD+ then drifts 1000 m away on every episode. Every rung here has both spacecraft
perturbed alike (the differential perturbation), and "free leader" is the leader's attitude.

The policies: PD+ and the MPC (model-based, each flown with the nominal model of the rung it
flies: they are the references, not the subjects of the mismatch; on ``realistic`` they do not
know the errors or the dispersion), and the learned policies, ``train.py --algo A --seed S``
with the shipped recipe on the training rungs (``--train-rungs``, default the bottom, the
default task and the top): trained on ``cw`` and flown up the ladder, trained on ``realistic``
and flown down it. A learned policy keeps its own interface on every rung (its recipe's
observation features, reward shaping and action map, e.g. the cubic map of the realistic
block); only the physics (orbit, perturbations, leader, navigation, actuator errors,
dispersion) is the rung's.

Each (policy, rung) is flown on the same ``--episodes`` held-out episodes (env seeds 100000+,
disjoint from every seed training and its evaluations use). Printed, and written to
``<log-folder>/ladder.{md,csv,yml}``: per rung, for the controllers the success rate and mean
delta-v with their 95 % bootstrap intervals over the episodes; for each training rung's policies
the IQM over the seeds of the success rate and of delta-v, each with its 95 %
stratified-bootstrap interval (:mod:`agents.stats`), and every seed's success; delta-v / PD+'s
on the same episodes. The figure ``<log-folder>/ladder.png`` shows success and delta-v against
the rung.

Examples::

    python benchmarks/ladder.py                             # PPO, seeds 0-2, 100 episodes
    python benchmarks/ladder.py --seeds 0 1 2 3 4 --jobs 2
    python benchmarks/ladder.py --episodes 4 --seeds 0 --train-rungs cw --train-args -n 20000
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import yaml
from learning import EVAL_SEED, _plain, check_seeds, train_one  # benchmarks/learning.py
from machine import describe

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents import ALGOS, CONTROLLERS, stats  # noqa: E402
from agents.envs import DEFAULT_ENV, make_venv  # noqa: E402
from agents.evaluate import evaluate, load_policy, read_run  # noqa: E402
from formation_env.config import merge_overrides  # noqa: E402

_OFF = {"j2": False, "drag": False, "gravity_gradient": False}

#: (name, what the rung adds, env keyword arguments): each rung one step up from the one before.
RUNGS = (
    ("cw", "circular leader, no perturbations, ideal sensors and actuators",
     {"scenario": "default", "orbit": {"eccentricity": 0.0}, "perturbations": _OFF}),
    ("elliptic", "+ the e = 0.2 orbit",
     {"scenario": "default", "perturbations": _OFF}),
    ("j2", "+ J2 and the gravity-gradient torque",
     {"scenario": "default", "perturbations": {"drag": False}}),
    ("drag", "+ drag (the default task)", {"scenario": "default"}),
    ("free_leader", "+ the leader's attitude free (rigid body)",
     {"scenario": "default", "leader_attitude": "rigid"}),
    ("realistic", "+ navigation and actuator errors, dispersion (the realistic scenario)",
     {"scenario": "realistic", "leader_attitude": "rigid"}),
)
RUNG_NAMES = tuple(r[0] for r in RUNGS)
#: env keyword arguments that are the physics (the rung's); the rest (observation, reward,
#: task, the action map in ``actuators``) is the policy's interface, kept on every rung.
PHYSICS_KEYS = ("scenario", "orbit", "perturbations", "leader", "follower", "leader_mode",
                "leader_attitude", "navigation", "dispersion", "dt", "substeps")
FIELDS = ("rung", "policy", "trained_on", "seed", "success_rate", "success_rate_low",
          "success_rate_high", "delta_v", "delta_v_low", "delta_v_high", "dv_ratio_pd",
          "final_position_error_median", "final_attitude_error_median", "episodes")


def rung_kwargs(name: str) -> dict:
    """The env keyword arguments of rung ``name``."""
    for rung, _, kwargs in RUNGS:
        if rung == name:
            return kwargs
    raise ValueError(f"rung must be one of {list(RUNG_NAMES)}, got {name!r}")


def flown_kwargs(policy_kwargs: dict | None, rung: str) -> dict:
    """The env keyword arguments a policy trained with ``policy_kwargs`` flies rung ``rung``
    with: its interface (observation, reward, task, the action map) and the rung's physics."""
    kept = {k: v for k, v in (policy_kwargs or {}).items() if k not in PHYSICS_KEYS}
    physics = rung_kwargs(rung)
    actuators = kept.get("actuators")
    if actuators is not None:  # only the action map is the policy's; errors are the rung's
        kept["actuators"] = {k: v for k, v in actuators.items() if k == "action_exponent"}
    return merge_overrides(kept, physics) if kept else dict(physics)


def cli_kwargs(kwargs: dict) -> list[str]:
    """``kwargs`` as train.py's ``--env-kwargs KEY:VALUE`` items (YAML flow values)."""
    out = []
    for key, value in kwargs.items():
        text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
        out.append(f"{key}:{text.removesuffix('...').strip()}")
    return out


def _row(summary: dict) -> dict:
    return {k: summary.get(k) for k in FIELDS if k in summary} | {
        "episodes": summary.get("episodes")}


def fly_controller(name: str, rung: str, episodes: int, env_id: str):
    venv = make_venv(env_id, episodes, "auto", EVAL_SEED, rung_kwargs(rung))
    summary, _, metrics = evaluate(CONTROLLERS[name](venv), venv)
    venv.close()
    return summary, metrics


def fly_run(run_dir: Path, rung: str, episodes: int, env_id: str):
    """The run's best model on ``episodes`` held-out episodes of ``rung``."""
    args, _ = read_run(run_dir)
    kwargs = flown_kwargs(args.get("env_kwargs"), rung)

    def factory(vecnorm):
        return make_venv(env_id, episodes, "auto", EVAL_SEED, kwargs,
                         normalize={} if vecnorm else None, normalize_path=vecnorm,
                         training=False, residual=args.get("residual"))

    model, venv, _ = load_policy(run_dir, factory, "best")
    summary, _, metrics = evaluate(model, venv)
    venv.close()
    return summary, metrics


def dv_ratio(metrics, reference) -> float:
    dv = np.mean([m["delta_v"] for m in metrics])
    return float(dv / np.mean([m["delta_v"] for m in reference]))


def _iqm(values) -> list:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    return list(stats.interval(v, "iqm")) if len(v) else [float("nan")] * 3


def aggregate(cells: list[dict]) -> list[dict]:
    """One row per (rung, policy): controllers as they are, learned policies as the IQM over
    their seeds with stratified-bootstrap intervals."""
    out = []
    for rung in RUNG_NAMES:
        here = [c for c in cells if c["rung"] == rung]
        for c in here:
            if c["seed"] == "-":
                out.append({**c, "kind": "controller"})
        for trained in dict.fromkeys(c["trained_on"] for c in here if c["seed"] != "-"):
            seeds = [c for c in here if c["trained_on"] == trained and c["seed"] != "-"]
            out.append({
                "kind": "learned", "rung": rung, "policy": seeds[0]["policy"],
                "trained_on": trained, "seeds": [c["seed"] for c in seeds],
                "success_by_seed": [c["success_rate"] for c in seeds],
                "success_iqm": _iqm([c["success_rate"] for c in seeds]),
                "delta_v_iqm": _iqm([c["delta_v"] for c in seeds]),
                "dv_ratio_pd": float(np.mean([c["dv_ratio_pd"] for c in seeds])),
            })
    return out


def _pct(v) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.0%}"


def _est(e, spec) -> str:
    return stats.Estimate(*e).format(spec)


def markdown(rows: list[dict], header: list[str]) -> str:
    lines = [*header, "",
             "| rung | policy | trained on | success | delta-v [m/s] | / PD+ | per seed |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["kind"] == "controller":
            succ = (f"{_pct(r['success_rate'])} [{_pct(r.get('success_rate_low'))}, "
                    f"{_pct(r.get('success_rate_high'))}]")
            dv = f"{r['delta_v']:.3f} [{r['delta_v_low']:.3f}, {r['delta_v_high']:.3f}]"
            lines.append(f"| {r['rung']} | {r['policy']} | - | {succ} | {dv} | "
                         f"{r['dv_ratio_pd']:.2f} | |")
        else:
            s = r["success_iqm"]
            succ = f"{_pct(s[0])} [{_pct(s[1])}, {_pct(s[2])}]"
            seeds = " / ".join(_pct(v) for v in r["success_by_seed"])
            lines.append(f"| {r['rung']} | {r['policy']} | {r['trained_on']} | {succ} | "
                         f"{_est(r['delta_v_iqm'], '.3f')} | {r['dv_ratio_pd']:.2f} | "
                         f"{seeds} |")
    lines += ["", "Controllers: the mean over the episodes [95 % bootstrap interval over the "
              "episodes]; learned: the IQM over the training seeds [95 % stratified-bootstrap "
              "interval over the seeds] of each seed's mean over the episodes, and each seed's "
              "success (seeds in order). / PD+: mean delta-v over PD+'s on the same episodes "
              "(learned: the mean of the seeds' ratios)."]
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(RUNG_NAMES))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    series: dict[str, list] = {}
    for r in rows:
        label = r["policy"] if r["kind"] == "controller" else \
            f"{r['policy']} trained on {r['trained_on']}"
        s, d = ((r["success_rate"], r["success_rate_low"], r["success_rate_high"]),
                (r["delta_v"], r["delta_v_low"], r["delta_v_high"])) \
            if r["kind"] == "controller" else (r["success_iqm"], r["delta_v_iqm"])
        series.setdefault(label, []).append((RUNG_NAMES.index(r["rung"]), s, d))
    for label, pts in series.items():
        idx = np.array([p[0] for p in pts])
        for ax, k in zip(axes, (1, 2)):
            v = np.array([p[k] for p in pts], dtype=float)
            line, = ax.plot(idx, v[:, 0], marker="o", label=label)
            ax.fill_between(idx, v[:, 1], v[:, 2], color=line.get_color(), alpha=0.15)
    for ax, ylabel in zip(axes, ("success rate", "delta-v [m/s]")):
        ax.set_xticks(x, RUNG_NAMES, rotation=20)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.03, 1.03)
    axes[0].legend(fontsize=8)
    axes[0].set_title("success per rung (controllers: episodes' mean; learned: IQM over seeds)")
    axes[1].set_title("delta-v per rung, with 95 % intervals")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", default="ppo", choices=sorted(ALGOS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds")
    p.add_argument("--train-rungs", nargs="+", default=["cw", "drag", "realistic"],
                   choices=RUNG_NAMES, help="the rungs policies are trained on")
    p.add_argument("--rungs", nargs="+", default=list(RUNG_NAMES), choices=RUNG_NAMES,
                   help="the rungs every policy is flown on")
    p.add_argument("--controllers", nargs="*", default=["pd", "mpc"],
                   choices=["pd", "smc", "mpc"], help="model-based references (pd is needed "
                   "for the / PD+ column and is always flown)")
    p.add_argument("--episodes", type=int, default=100, help="held-out episodes per rung")
    p.add_argument("--jobs", type=int, default=1, help="training runs at a time")
    p.add_argument("-f", "--log-folder", type=Path, default=Path("logs/ladder"))
    p.add_argument("--reuse", action="store_true",
                   help="fly a finished run of the same rung and seed already in the log folder "
                        "instead of training again")
    p.add_argument("--train-args", nargs=argparse.REMAINDER, default=[],
                   help="passed on to train.py (e.g. -n 30000); none: the recipe")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        check_seeds(args.seeds, args.episodes)
    except ValueError as err:
        p.error(str(err))
    if "--env-kwargs" in args.train_args:
        p.error("--train-args must not hold --env-kwargs: the training rung sets them")
    env_id = DEFAULT_ENV
    rungs = [r for r in RUNG_NAMES if r in args.rungs]
    controllers = list(dict.fromkeys(["pd", *args.controllers]))
    args.log_folder.mkdir(parents=True, exist_ok=True)
    header = [f"machine: {describe()}",
              f"{env_id}; {args.algo.upper()} (`train.py --algo {args.algo} --seed S "
              "--env-kwargs <rung>`, the shipped recipe"
              + (f", {' '.join(args.train_args)}" if args.train_args else "")
              + f") trained on {', '.join(args.train_rungs)}, seeds "
              f"{', '.join(map(str, args.seeds))}; {args.episodes} held-out episodes per rung "
              f"(env seeds {EVAL_SEED}+), the same for every policy"]
    print("\n".join(header), flush=True)

    jobs = [(rung, seed) for rung in args.train_rungs for seed in args.seeds]

    def train(job):
        rung, seed = job
        extra = [*args.train_args, "--env-kwargs", *cli_kwargs(rung_kwargs(rung))]
        run_dir, wall, summary = train_one(args.algo, seed, args.log_folder / rung, env_id,
                                           extra, args.reuse)
        print(f"  trained on {rung}, seed {seed}: {summary['timesteps']} steps in {wall:.0f} s "
              f"({summary.get('stopped_by', '')})", flush=True)
        return {"trained_on": rung, "seed": seed, "run_dir": str(run_dir), "wall_s": wall,
                "timesteps": summary["timesteps"], "stopped_by": summary.get("stopped_by", "")}

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        runs = list(pool.map(train, jobs))

    cells = []
    for rung in rungs:
        reference = None
        for name in controllers:
            t0 = time.perf_counter()
            try:
                summary, metrics = fly_controller(name, rung, args.episodes, env_id)
            except ImportError as err:  # the mpc needs the opt extra
                print(f"  {name}: skipped ({err})", flush=True)
                continue
            if name == "pd":
                reference = metrics
            cells.append({"rung": rung, "policy": name, "trained_on": "-", "seed": "-",
                          **_row(summary), "dv_ratio_pd": dv_ratio(metrics, reference)})
            print(f"  {rung}: {name} {summary['success_rate']:.0%}, delta-v "
                  f"{summary['delta_v']:.3f} m/s ({time.perf_counter() - t0:.0f} s)", flush=True)
        for run in runs:
            summary, metrics = fly_run(Path(run["run_dir"]), rung, args.episodes, env_id)
            cells.append({"rung": rung, "policy": args.algo, "trained_on": run["trained_on"],
                          "seed": run["seed"], **_row(summary),
                          "dv_ratio_pd": dv_ratio(metrics, reference)})
            print(f"  {rung}: {args.algo} trained on {run['trained_on']} seed {run['seed']} "
                  f"{summary['success_rate']:.0%}, delta-v {summary['delta_v']:.3f} m/s",
                  flush=True)
    rows = aggregate(cells)
    md = markdown(rows, header)
    print("\n" + md)
    folder = args.log_folder
    (folder / "ladder.md").write_text(md)
    with open(folder / "ladder.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(cells)
    with open(folder / "ladder.yml", "w") as f:
        yaml.safe_dump(_plain({"header": header, "runs": runs, "cells": cells, "rows": rows}),
                       f, sort_keys=False)
    fig = plot(rows, folder / "ladder.png")
    print(f"results: {folder}/ladder.{{md,csv,yml}}, {fig}")
    return {"runs": runs, "cells": cells, "rows": rows}


if __name__ == "__main__":
    main()
