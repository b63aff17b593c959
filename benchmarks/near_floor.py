"""Near the fuel floor (issue 26): learned policies distilled from the MPC against the MPC.

Evaluates policy files of ``agents.bc`` (``*.pt``; several training seeds and stages: cloning
alone, after DAgger) and, with ``--mpc`` / ``--pd``, the MPC and PD+ on the same held-out
episodes (env seeds ``--seed`` + i, 100000+ as ``benchmarks/learning.py``), in the datasets'
env (:data:`agents.datasets.DATASET_ENV_KWARGS` over the scenario). One row per policy:

* success rate, with its 95 % bootstrap interval over the episodes;
* delta-v / fuel floor: mean, median, and the mean over the successful episodes
  (:func:`agents.rollout.floor_ratios`, floors cached under ``~/.cache/formation_env/floors``);
* median final position error and settling time;
* compute time per env step on one thread: inside the batched evaluation (time in
  ``predict`` over the env steps it answered) and, for a learned policy, one observation at a
  time (the onboard case); with ``--mpc`` also the MPC's batched time over each policy's
  (batched and single), measured in the same run. ``--mpc-episodes M`` runs the MPC rows on
  the first M episodes only (the MPC costs seconds per episode).

The command line and the machine are printed with the table; ``--csv`` writes the rows::

    python benchmarks/near_floor.py --scenario default --mpc --pd \\
        logs/bc/default_s0.pt logs/bc/default_s1.pt logs/bc/default_s2.pt

Needs the ``opt`` extra (the floor, the MPC).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import shlex
import sys
import time
from pathlib import Path

# one core for every policy (numpy's BLAS would otherwise spread a batch over the cores, and
# spin on a busy machine): the times per step compare like with like
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.machine import describe  # noqa: E402


class Timed:
    """A policy whose ``predict`` calls are timed: ``seconds`` in total, ``steps`` env steps
    answered (the batch size of each call)."""

    def __init__(self, policy):
        self.policy, self.seconds, self.steps = policy, 0.0, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        t0 = time.perf_counter()
        out = self.policy.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)
        self.seconds += time.perf_counter() - t0
        self.steps += 1 if np.ndim(observation) == 1 else len(observation)
        return out


def single_step_us(policy, obs: np.ndarray, repeats: int = 2000) -> float:
    """Median over ``repeats`` calls of ``policy.predict`` on one observation [us]."""
    times = []
    for k in range(repeats):
        o = obs[k % len(obs)]
        t0 = time.perf_counter()
        policy.predict(o)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def evaluate_one(name: str, make, scenario: str, episodes: int, seed: int, cache=None) -> dict:
    """One policy (``make(venv)``) on the held-out episodes: the row of the table."""
    from agents import datasets
    from agents.envs import make_venv
    from agents.rollout import evaluate, floor_ratios

    venv = make_venv(datasets.ENV_ID, episodes, "auto", seed, datasets.env_kwargs_for(scenario))
    policy = make(venv)
    timed = Timed(policy)
    try:
        summary, eps, metrics = evaluate(timed, venv)
        summary.update(floor_ratios(eps, metrics, venv, seed, cache))
    finally:
        venv.close()
    ratios = np.array([m.get("delta_v_floor_ratio", math.nan) for m in metrics])
    ok = np.array([m["success"] > 0 for m in metrics])
    row = {"policy": name, "episodes": episodes,
           "success": summary["success_rate"], "success_low": summary.get("success_rate_low"),
           "success_high": summary.get("success_rate_high"),
           "dv_floor_mean": float(np.nanmean(ratios)),
           "dv_floor_median": float(np.nanmedian(ratios)),
           "dv_floor_success": float(np.nanmean(ratios[ok])) if ok.any() else math.nan,
           "final_position_median": summary["final_position_error_median"],
           "settling_median": summary.get("settling_time_median", math.nan),
           "delta_v": summary["delta_v"],
           "us_per_step_batched": 1e6 * timed.seconds / max(timed.steps, 1)}
    if hasattr(policy, "obs_mean"):  # a learned policy: one observation at a time
        rng = np.random.default_rng(0)
        obs = (policy.obs_mean + policy.obs_std * rng.normal(size=(64, policy.obs_dim))
               ).astype(np.float32)
        row["us_per_step_single"] = single_step_us(policy, obs)
    return row


def _fmt(v, f="{:.3g}"):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f.format(v)


def table(rows: list[dict], mpc_us: float | None) -> str:
    head = ("| policy | episodes | success [95 % CI] | delta-v / floor mean | median | mean of "
            "successes | final |e_p| median [m] | settling median [s] | us/step batched | "
            "us/step single | MPC / policy time |")
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        ci = (f" [{_fmt(r['success_low'], '{:.0%}')}, {_fmt(r['success_high'], '{:.0%}')}]"
              if r.get("success_low") is not None else "")
        ratio = ""
        if mpc_us and not r["policy"].startswith("mpc") and r.get("us_per_step_single"):
            ratio = (f"{mpc_us / r['us_per_step_batched']:.0f} batched, "
                     f"{mpc_us / r['us_per_step_single']:.0f} single")
        lines.append(
            f"| {r['policy']} | {r['episodes']} | {_fmt(r['success'], '{:.0%}')}{ci} | "
            f"{_fmt(r['dv_floor_mean'])} | {_fmt(r['dv_floor_median'])} | "
            f"{_fmt(r['dv_floor_success'])} | {_fmt(r['final_position_median'])} | "
            f"{_fmt(r['settling_median'], '{:.0f}')} | "
            f"{_fmt(r['us_per_step_batched'], '{:.1f}')} | "
            f"{_fmt(r.get('us_per_step_single'), '{:.1f}')} | {ratio} |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("policies", nargs="*", type=Path, help="agents.bc policy files (*.pt)")
    p.add_argument("--scenario", default="default", choices=("default", "hard", "realistic"))
    p.add_argument("-n", "--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=100000, help="first held-out env seed")
    p.add_argument("--mpc", action="store_true", help="also the MPC (the expert, and the timing "
                                                      "reference)")
    p.add_argument("--expert", action="store_true",
                   help="also the MPC as the recipe's expert (configs/bc.yml expert_kwargs: "
                        "the tightened ball, the longer hold)")
    p.add_argument("--pd", action="store_true", help="also PD+")
    p.add_argument("--mpc-episodes", type=int, default=None,
                   help="the MPC rows on the first M of the episodes only (default: all; the "
                        "MPC costs seconds per episode)")
    p.add_argument("--floor-cache", type=Path, default=None)
    p.add_argument("--csv", type=Path, default=None, help="write the rows to this CSV file")
    args = p.parse_args(argv)
    from agents import CONTROLLERS, bc, datasets

    print(f"machine: {describe()}")
    print("command: python benchmarks/near_floor.py " + shlex.join(argv if argv is not None
                                                                     else sys.argv[1:]))
    todo = [("mpc", CONTROLLERS["mpc"])] if args.mpc else []
    if args.expert:
        kw = bc.recipe(args.scenario).get("expert_kwargs") or {}
        todo.append(("mpc expert " + " ".join(f"{k}={v:g}" for k, v in kw.items()),
                     lambda venv: datasets.controller("mpc", venv, kw)))
    todo += [("pd", CONTROLLERS["pd"])] if args.pd else []
    for path in args.policies:
        todo.append((path.stem, lambda venv, path=path: bc.load(path)))
    rows = []
    for name, make in todo:
        t0 = time.perf_counter()
        n = args.mpc_episodes if name.startswith("mpc") and args.mpc_episodes else args.episodes
        rows.append(evaluate_one(name, make, args.scenario, n, args.seed, args.floor_cache))
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", flush=True)
    mpc_us = next((r["us_per_step_batched"] for r in rows if r["policy"] == "mpc"), None)
    for r in rows:
        if mpc_us and r.get("us_per_step_single"):
            r["mpc_over_policy_batched"] = mpc_us / r["us_per_step_batched"]
            r["mpc_over_policy_single"] = mpc_us / r["us_per_step_single"]
    print(f"\n{args.scenario}, env seeds {args.seed} to {args.seed + args.episodes - 1} (a row "
          "of n episodes: the first n)\n")
    print(table(rows, mpc_us))
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=sorted({k for r in rows for k in r}))
            w.writeheader()
            w.writerows(rows)
    return rows


if __name__ == "__main__":
    main()
