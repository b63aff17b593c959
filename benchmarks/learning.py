"""Learning benchmark: train with the shipped configs for a wall-time budget, over seeds, and
compare with the model-based baselines. ``python benchmarks/learning.py``

For each algorithm and seed it runs ``train.py --algo A --seed S --max-minutes B`` (one process
at a time, one torch thread: the budget is wall time on one core), then evaluates the best model
(by the run's own evaluations) and the final model on the same ``--episodes`` episodes (fixed
seeds) as the PD+ and sliding-surface controllers. Printed: success rate, final position and
attitude errors, delta-v (and its ratio to PD+'s), steps trained and wall time, with the
machine. Results also go to ``<log-folder>/results.yml``. The target of the issue: some
algorithm reaches >= 90 % success within 60 minutes with delta-v within 1.2x of PD+.

Examples::

    python benchmarks/learning.py                                   # sac and ppo, 60 min x 3
    python benchmarks/learning.py --algos ppo --budget-minutes 10 --seeds 3 --episodes 20
    python benchmarks/learning.py --budget-minutes 1 --seeds 1 --episodes 2   # a quick check
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from machine import describe  # benchmarks/machine.py, beside this script

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents import ALGOS, CONTROLLERS  # noqa: E402
from agents.envs import DEFAULT_ENV, make_venv  # noqa: E402
from agents.evaluate import evaluate, load_policy, read_run  # noqa: E402

EVAL_SEED = 100_000
COLUMNS = ("success_rate", "final_position_error_median", "final_attitude_error_median",
           "tail_position_error", "delta_v", "settling_time")


def train_one(algo, seed, budget_minutes, log_folder, env_id, extra):
    """Run train.py under the budget; return (run folder, wall seconds, steps)."""
    cmd = [
        sys.executable, str(ROOT / "train.py"), "--algo", algo, "--env", env_id,
        "--seed", str(seed), "-n", str(10**10), "--max-minutes", str(budget_minutes),
        "-f", str(log_folder), "--threads", "1", "--summary-episodes", "0",
        "--no-progress", "--verbose", "0", *extra,
    ]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}")
    line = next(s for s in out.stdout.splitlines() if s.startswith("run folder: "))
    run_dir = Path(line.split()[2])
    summary = yaml.safe_load((run_dir / "summary.yml").read_text())
    return run_dir, wall, summary["timesteps"]


def evaluate_run(run_dir, which, episodes, env_id):
    args, _ = read_run(run_dir)

    def factory(vecnorm):
        return make_venv(env_id, episodes, "auto", EVAL_SEED, args.get("env_kwargs") or {},
                         normalize={} if vecnorm else None, normalize_path=vecnorm,
                         training=False, residual=args.get("residual"))

    model, venv, _ = load_policy(run_dir, factory, which)
    summary, _, _ = evaluate(model, venv)
    venv.close()
    return summary


def evaluate_controller(name, episodes, env_id):
    venv = make_venv(env_id, episodes, "auto", EVAL_SEED)
    summary, _, _ = evaluate(CONTROLLERS[name](venv), venv)
    venv.close()
    return summary


def _fmt(v, spec):
    return "n/a" if v is None or not np.isfinite(v) else format(v, spec)


def row(label, s, pd_dv, steps="", wall=""):
    ratio = s["delta_v"] / pd_dv if pd_dv else float("nan")
    return (f"{label:<22} {_fmt(s['success_rate'], '>6.0%')} "
            f"{_fmt(s['final_position_error_median'], '>10.3g')} "
            f"{_fmt(s['final_attitude_error_median'], '>10.3g')} "
            f"{_fmt(s['delta_v'], '>8.3f')} {_fmt(ratio, '>6.2f')} "
            f"{_fmt(s['settling_time'], '>8.0f')} {steps:>10} {wall:>8}")


def mean_summary(summaries):
    out = {}
    for k in COLUMNS:
        v = np.array([np.nan if s[k] is None else s[k] for s in summaries], dtype=float)
        out[k] = float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algos", nargs="+", default=["sac", "ppo"], choices=sorted(ALGOS))
    p.add_argument("--budget-minutes", type=float, default=60.0, help="wall time per run")
    p.add_argument("--seeds", type=int, default=3, help="seeds per algorithm (0, 1, ...)")
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    p.add_argument("--env", default=DEFAULT_ENV)
    p.add_argument("-f", "--log-folder", type=Path, default=Path("logs/benchmark"))
    p.add_argument("--train-args", nargs=argparse.REMAINDER, default=[],
                   help="passed on to train.py (e.g. --eval-freq 50000)")
    args = p.parse_args(argv)
    args.log_folder.mkdir(parents=True, exist_ok=True)

    print(f"machine: {describe()}")
    print(f"env {args.env}; budget {args.budget_minutes:g} min per run on one core (one torch "
          f"thread), {args.seeds} seed(s), {args.episodes} evaluation episodes (seeds "
          f"{EVAL_SEED}+); configs/<algo>.yml as shipped", flush=True)
    results = {"machine": describe(), "budget_minutes": args.budget_minutes, "baselines": {},
               "runs": []}
    for name in CONTROLLERS:
        t0 = time.perf_counter()
        results["baselines"][name] = evaluate_controller(name, args.episodes, args.env)
        results["baselines"][name]["eval_wall_s"] = time.perf_counter() - t0
    for algo in args.algos:
        for seed in range(args.seeds):
            run_dir, wall, steps = train_one(algo, seed, args.budget_minutes, args.log_folder,
                                             args.env, args.train_args)
            entry = {"algo": algo, "seed": seed, "run_dir": str(run_dir), "wall_s": wall,
                     "timesteps": steps}
            for which in ("best", "final"):
                entry[which] = evaluate_run(run_dir, which, args.episodes, args.env)
            results["runs"].append(entry)
            print(f"  {algo} seed {seed}: {steps} steps in {wall:.0f} s, success best "
                  f"{entry['best']['success_rate']:.0%} / final "
                  f"{entry['final']['success_rate']:.0%}", flush=True)

    pd_dv = results["baselines"]["pd"]["delta_v"]
    header = (f"{'policy':<22} {'succ':>6} {'pos err m':>10} {'att err °':>10} "
              f"{'dv m/s':>8} {'dv/PD':>6} {'settle s':>8} {'steps':>10} {'wall s':>8}")
    print("\n" + header + "\n" + "-" * len(header))
    for name, s in results["baselines"].items():
        print(row(f"{name} (controller)", s, pd_dv))
    verdict = []
    for algo in args.algos:
        runs = [r for r in results["runs"] if r["algo"] == algo]
        for which in ("best", "final"):
            m = mean_summary([r[which] for r in runs])
            steps = f"{np.mean([r['timesteps'] for r in runs]):.0f}"
            wall = f"{np.mean([r['wall_s'] for r in runs]):.0f}"
            print(row(f"{algo} {which} ({len(runs)} seeds)", m, pd_dv, steps, wall))
            ok = m["success_rate"] >= 0.9 and m["delta_v"] <= 1.2 * pd_dv
            verdict.append((f"{algo} {which}", ok))
        for r in runs:
            print(row(f"  seed {r['seed']} best", r["best"], pd_dv, str(r["timesteps"]),
                      f"{r['wall_s']:.0f}"))
    print("errors: medians of the final errors over episodes (means over seeds); dv: mean "
          "delta-v; settle: mean settling time of the settled episodes")
    met = [name for name, ok in verdict if ok]
    print(f"target (>= 90 % success, delta-v <= 1.2 x PD+ = {1.2 * pd_dv:.3f} m/s, within "
          f"{args.budget_minutes:g} min): " + (f"met by {', '.join(met)}" if met else "not met"))
    out = args.log_folder / "results.yml"
    with open(out, "w") as f:
        yaml.safe_dump(_plain(results), f, sort_keys=False)
    print(f"results: {out}")
    return results


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


if __name__ == "__main__":
    main()
