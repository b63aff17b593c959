"""Learning benchmark: the shipped recipes over seeds, on held-out episodes, against PD+.
``python benchmarks/learning.py``

For each algorithm and seed it runs the README's command, ``train.py --algo A --seed S`` with
the shipped ``configs/<algo>.yml`` (its step cap and the default stopping rule: success >= 95 %
in two consecutive evaluations of 20 episodes, or the recipe's ``eval_episodes``), one torch
thread per run. Then it evaluates the run's best model (by evaluated success, then return)
and its final model on ``--episodes`` held-out episodes (env seeds 100000+, disjoint from
every seed training or its evaluations use), the same episodes as the PD+ and
sliding-surface controllers.

Printed, and written to ``<log-folder>/results.{csv,md,yml}``: per seed the success rate (with
its 95 % bootstrap interval over the episodes), the medians of the final position and attitude
errors, delta-v and its ratio to PD+'s on the same episodes, the mean over the episodes of
delta-v / the episode's fuel floor (the convex fuel-optimal transfer of :mod:`agents.optimal`,
solved once per episode and cached on disk; needs the ``opt`` extra, else n/a), settling time,
steps trained, wall time and the rule that stopped the run; per algorithm the interquartile
mean (IQM) over seeds of the success rate, delta-v / floor and the final errors, each with its
95 % stratified-bootstrap interval (:mod:`agents.stats`, the statistics of Agarwal et al.
2021), the min success and how many seeds reached 95 %. The controllers' rows include the MPC
baseline when the ``opt`` extra is installed. The figure ``<log-folder>/learning_curves.png``
shows each seed's evaluated success rate against wall time and against steps (from the runs'
``evaluations.npz``); ``<log-folder>/profiles.png`` the performance profiles (the fraction of
seeds above each held-out success rate, with bands).

``--jobs 2`` trains two seeds at a time (on a 2-core machine each then has one core but shares
the memory bus: wall times are then those of a busy machine, noted in the output).

Examples::

    python benchmarks/learning.py                                  # sac and ppo, seeds 0-4
    python benchmarks/learning.py --algos ppo --seeds 0 1 2 --episodes 100
    python benchmarks/learning.py --algos sac --seeds 0 --episodes 4 --train-args -n 30000
    python benchmarks/learning.py --env FormationGoal6DOF-v0 --algos sac --seeds 0 1 2
    python benchmarks/learning.py --scenario realistic --algos ppo --seeds 0 1 2

``--scenario NAME`` flies every policy on that named scenario (``configs/envs/NAME.yml``):
the controllers' episodes, and ``train.py --env-kwargs scenario:NAME`` (which takes the
recipe's ``<env id>@NAME`` block where the config file has one).

With ``--env FormationGoal6DOF-v0`` (SAC + HER, the recipe's ``FormationGoal6DOF-v0`` block) the
held-out episodes are unseen targets too: each env seed draws its own goal, and PD+ and the
sliding-surface controller fly to it (they read the episode's goal from the env's plant).
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import yaml
from machine import describe  # benchmarks/machine.py, beside this script

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents import ALGOS, CONTROLLERS, stats  # noqa: E402
from agents.env_ids import controllers_for  # noqa: E402
from agents.envs import DEFAULT_ENV, make_venv  # noqa: E402
from agents.evaluate import evaluate, floor_ratios, load_policy, read_run  # noqa: E402

EVAL_SEED = 100_000
#: A run of seed S (one session, fewer than 10,000 envs) draws its training envs from
#: ``S + i``, its evaluations from ``S + 10000 + i`` and its final summary from ``S + 20000 + i``
#: (agents/session.py, agents/summary.py): all inside ``[S, S + RUN_SPAN)``.
RUN_SPAN = 30_000
SOLVED = 0.95
FIELDS = ("policy", "seed", "model", "success_rate", "success_rate_low", "success_rate_high",
          "final_position_error_median",
          "final_attitude_error_median", "delta_v", "dv_ratio_pd", "dv_ratio_floor",
          "settling_time", "timesteps", "wall_s", "stopped_by")
#: --floor-cache: where the fuel floors are cached (None: agents.optimal's default folder)
FLOOR_CACHE = None


def check_seeds(seeds, episodes: int) -> None:
    """``ValueError`` for a training seed whose env seeds ``[S, S + RUN_SPAN)`` could meet the
    held-out episodes' ``[EVAL_SEED, EVAL_SEED + episodes)``: the held-out set stays disjoint
    from everything training and its evaluations see."""
    lo, hi = EVAL_SEED, EVAL_SEED + episodes
    for s in seeds:
        if s < 0:
            raise ValueError(f"--seeds: a seed must be >= 0, got {s}")
        if s < hi and lo < s + RUN_SPAN:
            raise ValueError(f"--seeds: seed {s} trains and evaluates on env seeds [{s}, "
                             f"{s + RUN_SPAN}), which meet the held-out episodes' [{lo}, {hi}):"
                             f" pick seeds below {lo - RUN_SPAN + 1} or from {hi} on")


def train_one(algo, seed, log_folder, env_id, extra, reuse=False):
    """Run train.py; return (run folder, wall seconds, summary dict). With ``reuse``, a finished
    run already in the log folder is taken instead (its wall time from its summary.yml)."""
    log = Path(log_folder) / algo / f"seed{seed}"
    done = sorted(log.glob(f"{algo}/*/summary.yml"))
    if reuse and done:
        summary = yaml.safe_load(done[-1].read_text())
        return done[-1].parent, float(summary["wall_time_s"]), summary
    cmd = [sys.executable, str(ROOT / "train.py"), "--algo", algo, "--env", env_id,
           "--seed", str(seed), "-f", str(log), "--threads", "1", "--summary-episodes", "0",
           "--no-progress", "--verbose", "0", *extra]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{out.stdout[-2000:]}\n{out.stderr[-3000:]}")
    line = next(s for s in out.stdout.splitlines() if s.startswith("run folder: "))
    run_dir = Path(line.split()[2])
    summary = yaml.safe_load((run_dir / "summary.yml").read_text())
    return run_dir, wall, summary


def evaluate_run(run_dir, which, episodes, env_id):
    args, _ = read_run(run_dir)

    def factory(vecnorm):
        return make_venv(env_id, episodes, "auto", EVAL_SEED, args.get("env_kwargs") or {},
                         normalize={} if vecnorm else None, normalize_path=vecnorm,
                         training=False, residual=args.get("residual"))

    model, venv, _ = load_policy(run_dir, factory, which)
    summary, episodes, metrics = evaluate(model, venv)
    summary.update(floor_ratios(episodes, metrics, venv, EVAL_SEED, FLOOR_CACHE))
    venv.close()
    return summary, metrics


def evaluate_controller(name, episodes, env_id, env_kwargs=None):
    venv = make_venv(env_id, episodes, "auto", EVAL_SEED, env_kwargs or {})
    summary, eps, metrics = evaluate(CONTROLLERS[name](venv), venv)
    summary.update(floor_ratios(eps, metrics, venv, EVAL_SEED, FLOOR_CACHE))
    venv.close()
    return summary, metrics


def dv_ratio(metrics, pd_metrics):
    """Mean over episodes of delta-v / PD+'s delta-v on the same episode."""
    dv = np.array([m["delta_v"] for m in metrics])
    ref = np.array([m["delta_v"] for m in pd_metrics])
    return float(np.mean(dv) / np.mean(ref))


def _fmt(v, spec):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return format(v, spec)


def table_rows(results):
    rows = []
    for name, b in results["baselines"].items():
        rows.append({"policy": f"{name} (controller)", "seed": "-", "model": "-", **b["row"]})
    for r in results["runs"]:
        for which in ("best", "final"):
            rows.append({"policy": r["algo"], "seed": r["seed"], "model": which,
                         **r[which]["row"], "timesteps": r["timesteps"],
                         "wall_s": round(r["wall_s"]), "stopped_by": r["stopped_by"]})
    return rows


def _row(summary, ratio):
    return {k: summary.get(k) for k in FIELDS if k in summary} | {
        "dv_ratio_pd": ratio, "dv_ratio_floor": summary.get("delta_v_floor_ratio")}


def _success(row):
    """``"95% [89%, 98%]"``: the success rate and its 95 % interval over the episodes."""
    lo, hi = row.get("success_rate_low"), row.get("success_rate_high")
    if lo is None or hi is None or not (np.isfinite(lo) and np.isfinite(hi)):
        return _fmt(row.get("success_rate"), ".0%")
    return f"{_fmt(row.get('success_rate'), '.0%')} [{lo:.0%}, {hi:.0%}]"


def markdown(rows, aggregates, header_lines):
    cols = ("policy", "seed", "model", "success", "final pos. err. [m]", "final att. err. [deg]",
            "delta-v [m/s]", "/ PD+", "/ floor", "settling [s]", "steps", "wall [s]",
            "stopped by")
    lines = [*header_lines, "", "| " + " | ".join(cols) + " |",
             "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join([
            str(r["policy"]), str(r["seed"]), str(r["model"]),
            _success(r), _fmt(r.get("final_position_error_median"), ".3g"),
            _fmt(r.get("final_attitude_error_median"), ".3g"), _fmt(r.get("delta_v"), ".3f"),
            _fmt(r.get("dv_ratio_pd"), ".2f"), _fmt(r.get("dv_ratio_floor"), ".2f"),
            _fmt(r.get("settling_time"), ".0f"),
            str(r.get("timesteps", "")), str(r.get("wall_s", "")),
            str(r.get("stopped_by", "")).split(":")[0]]) + " |")
    lines += ["", "Over seeds: IQM [95 % stratified-bootstrap interval] (agents.stats; an "
              "interval over 3-5 seeds is wide, and says so).", "",
              "| policy | model | seeds | >= 95 % | success IQM | delta-v / floor IQM | "
              "final pos. err. IQM [m] | final att. err. IQM [deg] | min success | "
              "mean delta-v / PD+ | max wall [s] | mean steps |",
              "|" + "---|" * 12]
    for a in aggregates:
        lines.append(f"| {a['algo']} | {a['model']} | {a['seeds']} | {a['solved']} | "
                     f"{_ci(a.get('success_iqm'), '.2f')} | {_ci(a.get('dv_floor_iqm'), '.2f')} | "
                     f"{_ci(a.get('final_position_iqm'), '.2g')} | "
                     f"{_ci(a.get('final_attitude_iqm'), '.2g')} | {a['min_success']:.0%} | "
                     f"{a['mean_dv_ratio']:.2f} | {a['max_wall_s']:.0f} | {a['mean_steps']:.0f} |")
    return "\n".join(lines) + "\n"


#: Figures aggregated over seeds with the IQM and its 95 % stratified-bootstrap interval
#: (:mod:`agents.stats`): (aggregate key, row key).
IQM_FIELDS = (("success", "success_rate"), ("dv_floor", "dv_ratio_floor"),
              ("final_position", "final_position_error_median"),
              ("final_attitude", "final_attitude_error_median"))


def aggregate(results):
    out = []
    for algo in dict.fromkeys(r["algo"] for r in results["runs"]):
        runs = [r for r in results["runs"] if r["algo"] == algo]
        for which in ("best", "final"):
            succ = np.array([r[which]["row"]["success_rate"] for r in runs])
            entry = {
                "algo": algo, "model": which, "seeds": len(runs),
                "solved": int(np.sum(succ >= SOLVED)), "min_success": float(succ.min()),
                "median_success": float(np.median(succ)),
                "mean_dv_ratio": float(np.mean([r[which]["row"]["dv_ratio_pd"] for r in runs])),
                "mean_dv_ratio_floor": _mean_or_none(
                    [r[which]["row"].get("dv_ratio_floor") for r in runs]),
                "max_wall_s": float(max(r["wall_s"] for r in runs)),
                "mean_steps": float(np.mean([r["timesteps"] for r in runs])),
            }
            for key, row_key in IQM_FIELDS:
                entry[f"{key}_iqm"] = _iqm_over_seeds([r[which]["row"].get(row_key)
                                                       for r in runs])
            out.append(entry)
    return out


def _iqm_over_seeds(values):
    """[IQM, low, high] over the seeds' values (95 % stratified bootstrap; NaN bounds with
    one seed), or None where no seed has a finite value."""
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return list(stats.interval(v, "iqm")) if len(v) else None


def _ci(e, spec):
    """An ``[IQM, low, high]`` as ``"IQM [low, high]"`` (``"n/a"`` for None)."""
    if e is None:
        return "n/a"
    return stats.Estimate(*e).format(spec)


def plot_profiles(results, path):
    """Performance profiles over the seeds (best models): the fraction of seeds whose
    held-out success rate exceeds each threshold, with 95 % bootstrap bands."""
    taus = np.linspace(0.0, 1.0, 101)
    profiles = {}
    for algo in dict.fromkeys(r["algo"] for r in results["runs"]):
        succ = [r["best"]["row"]["success_rate"] for r in results["runs"] if r["algo"] == algo]
        profiles[algo] = stats.performance_profile(np.asarray(succ, dtype=float), taus)
    if not profiles:
        return None
    return stats.plot_profiles(profiles, taus, path, xlabel=r"held-out success rate $\tau$",
                               title="performance profiles over training seeds (best models)")


def _mean_or_none(values):
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return float(np.mean(v)) if len(v) else None


def plot_curves(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    algos = list(dict.fromkeys(r["algo"] for r in results["runs"]))
    fig, axes = plt.subplots(len(algos), 2, figsize=(11, 3.4 * len(algos)), squeeze=False)
    for row, algo in zip(axes, algos):
        sizes = set()  # episodes per evaluation (the recipe's eval_episodes, else 20)
        for r in (r for r in results["runs"] if r["algo"] == algo):
            npz = Path(r["run_dir"]) / "evaluations.npz"
            data = np.load(npz) if npz.is_file() else {}
            if "successes" not in data:
                continue
            succ = np.mean(data["successes"], axis=1)
            sizes.add(data["successes"].shape[1])
            steps = data["timesteps"]
            wall = data["wall_time"] if "wall_time" in data.files else np.full(len(steps), np.nan)
            row[0].plot(wall / 60.0, succ, marker=".", label=f"seed {r['seed']}")
            row[1].plot(steps / 1e6, succ, marker=".", label=f"seed {r['seed']}")
        for ax, xlabel in zip(row, ("wall time [min]", "env steps [millions]")):
            ax.axhline(SOLVED, color="k", ls="--", lw=0.8, label="95 % (stopping rule)")
            ax.set_xlabel(xlabel)
            ax.set_ylabel("evaluation success rate")
            ax.set_ylim(-0.03, 1.03)
            size = "/".join(str(n) for n in sorted(sizes)) or "training"
            ax.set_title(f"{algo.upper()}: success of the {size}-episode evaluations during "
                         "training")
            ax.grid(alpha=0.3)
        row[1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algos", nargs="+", default=["sac", "ppo"], choices=sorted(ALGOS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4],
                   help="training seeds")
    p.add_argument("--episodes", type=int, default=100, help="held-out evaluation episodes")
    p.add_argument("--jobs", type=int, default=1, help="training runs at a time")
    p.add_argument("--env", default=DEFAULT_ENV)
    p.add_argument("-f", "--log-folder", type=Path, default=Path("logs/benchmark"))
    p.add_argument("--reuse", action="store_true",
                   help="evaluate a finished run of the same algo and seed already in the log "
                        "folder instead of training again (wall time: train.py's own)")
    p.add_argument("--merge", nargs="+", type=Path, default=None, metavar="RESULTS_YML",
                   help="no training: merge the results.yml of earlier invocations (same "
                        "episodes, e.g. seeds run by several processes) into one table")
    p.add_argument("--from-csv", type=Path, default=None, metavar="RESULTS_CSV",
                   help="no training: the tables again from an earlier invocation's "
                        "results.csv (the per-seed rows as recorded; the aggregates over "
                        "seeds, and the success intervals over the --episodes episodes from "
                        "each row's success count, recomputed), into --log-folder")
    p.add_argument("--floor-cache", type=Path, default=None,
                   help="folder of the cached fuel floors (default: agents.optimal's)")
    p.add_argument("--scenario", default=None,
                   help="a named scenario (configs/envs/NAME.yml) for every policy")
    p.add_argument("--train-args", nargs=argparse.REMAINDER, default=[],
                   help="passed on to train.py (e.g. -n 30000); none: the README command")
    args = p.parse_args(argv)
    try:
        check_seeds(args.seeds, args.episodes)
    except ValueError as err:
        p.error(str(err))
    env_kwargs = {}
    if args.scenario is not None:
        env_kwargs = {"scenario": args.scenario}
        args.train_args = with_scenario(args.train_args, args.scenario)
    args.log_folder.mkdir(parents=True, exist_ok=True)
    global FLOOR_CACHE
    FLOOR_CACHE = args.floor_cache
    if args.merge:
        return merge(args.merge, args.log_folder)
    if args.from_csv:
        return from_csv(args.from_csv, args.episodes, args.log_folder)

    machine = describe()
    header = [
        f"machine: {machine}",
        f"env {args.env}; `train.py --algo A --seed S` with the shipped configs"
        + (f" and {' '.join(args.train_args)}" if args.train_args else "")
        + f"; one torch thread per run, {args.jobs} run(s) at a time; {args.episodes} held-out "
        f"evaluation episodes (env seeds {EVAL_SEED}+), the same for every policy",
    ]
    print("\n".join(header), flush=True)
    results = {"machine": machine, "jobs": args.jobs, "episodes": args.episodes,
               "train_args": args.train_args, "baselines": {}, "runs": []}
    pd_metrics = None
    for name in controllers_for(args.env, CONTROLLERS):
        try:
            summary, metrics = evaluate_controller(name, args.episodes, args.env, env_kwargs)
        except ImportError as err:  # the mpc needs the opt extra
            print(f"  {name}: skipped ({err})", flush=True)
            continue
        if pd_metrics is None:  # the reference of the "/ PD+" column (docking: the first)
            pd_metrics = metrics
        results["baselines"][name] = {"summary": summary, "metrics": metrics}
    for b in results["baselines"].values():
        b["row"] = _row(b["summary"], dv_ratio(b["metrics"], pd_metrics))

    jobs = [(algo, seed) for algo in args.algos for seed in args.seeds]

    def one(job):
        algo, seed = job
        run_dir, wall, summary = train_one(algo, seed, args.log_folder, args.env,
                                           args.train_args, args.reuse)
        entry = {"algo": algo, "seed": seed, "run_dir": str(run_dir), "wall_s": wall,
                 "timesteps": summary["timesteps"], "stopped_by": summary.get("stopped_by", "")}
        for which in ("best", "final"):
            s, m = evaluate_run(run_dir, which, args.episodes, args.env)
            entry[which] = {"summary": s, "row": _row(s, dv_ratio(m, pd_metrics))}
        print(f"  {algo} seed {seed}: {entry['timesteps']} steps in {wall:.0f} s "
              f"({entry['stopped_by']}); success best {entry['best']['row']['success_rate']:.0%}"
              f" / final {entry['final']['row']['success_rate']:.0%}", flush=True)
        return entry

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        results["runs"] = list(pool.map(one, jobs))

    for b in results["baselines"].values():
        b.pop("metrics")
    return write(results, header, args.log_folder)


def with_scenario(train_args, scenario):
    """``train_args`` with ``scenario:NAME`` added to its ``--env-kwargs`` (one is added when
    there is none: train.py takes the last ``--env-kwargs`` only)."""
    args = list(train_args)
    if "--env-kwargs" not in args:
        return [*args, "--env-kwargs", f"scenario:{scenario}"]
    i = args.index("--env-kwargs")
    return [*args[:i + 1], f"scenario:{scenario}", *args[i + 1:]]


def merge(paths, log_folder):
    """One table from several results.yml files of runs on the same held-out episodes."""
    parts = [yaml.safe_load(Path(p).read_text()) for p in paths]
    first = parts[0]
    for p, part in zip(paths, parts):
        if (part["episodes"], part["train_args"]) != (first["episodes"], first["train_args"]):
            raise SystemExit(f"--merge: {p} ran other episodes or train args than {paths[0]}")
    results = {**first, "runs": sorted((r for part in parts for r in part["runs"]),
                                       key=lambda r: (r["algo"], r["seed"])),
               "jobs": sum(part["jobs"] for part in parts)}
    header = [f"machine: {first['machine']}",
              f"merged from {len(parts)} benchmark processes run at the same time "
              f"({results['jobs']} training runs at a time in all); `train.py --algo A --seed S`"
              f" with the shipped configs; {first['episodes']} held-out evaluation episodes "
              f"(env seeds {EVAL_SEED}+), the same for every policy"]
    print("\n".join(header))
    return write(results, header, log_folder)


def from_csv(path, episodes, log_folder):
    """The tables of an earlier invocation from its ``results.csv``: the per-seed rows as they
    were recorded, the aggregates over seeds recomputed (:func:`aggregate`), and a row's
    success interval over its ``episodes`` episodes, where the file has none, from its success
    count (the bootstrap interval of a 0/1 mean depends on the count alone, up to the
    resampling's Monte-Carlo error). The header keeps the lines above the table of the
    ``results.md`` beside the file (the machine and the command), where there is one."""
    path = Path(path)
    with open(path, newline="") as f:
        records = list(csv.DictReader(f))
    if not records or not set(FIELDS[:4]) <= set(records[0]):
        raise SystemExit(f"--from-csv: {path} is not a benchmarks/learning.py results.csv "
                         f"(columns {list(FIELDS)})")

    def number(text):
        try:
            return float(text)
        except (TypeError, ValueError):
            return None

    def row(rec):
        out = {k: number(rec.get(k)) for k in FIELDS[3:-3] if k in rec}
        rate = out.get("success_rate")
        if out.get("success_rate_low") is None and rate is not None and episodes > 1:
            k = round(rate * episodes)
            est = stats.interval(np.r_[np.ones(k), np.zeros(episodes - k)], "mean")
            out["success_rate_low"], out["success_rate_high"] = est.low, est.high
        return out

    results = {"baselines": {}, "runs": [], "episodes": episodes}
    runs = {}
    for rec in records:
        if rec["policy"].endswith("(controller)"):
            results["baselines"][rec["policy"].removesuffix(" (controller)")] = {"row": row(rec)}
            continue
        key = (rec["policy"], int(rec["seed"]))
        run = runs.setdefault(key, {
            "algo": rec["policy"], "seed": int(rec["seed"]), "run_dir": "",
            "wall_s": number(rec.get("wall_s")) or 0.0,
            "timesteps": int(number(rec.get("timesteps")) or 0),
            "stopped_by": rec.get("stopped_by", "")})
        run[rec["model"]] = {"row": row(rec)}
    results["runs"] = [r for r in runs.values() if "best" in r and "final" in r]
    md = path.with_suffix(".md")
    kept = []
    if md.is_file():
        for line in md.read_text().splitlines():
            if line.startswith("|"):
                break
            kept.append(line)
    while kept and not kept[-1].strip():
        kept.pop()
    header = [*kept, f"(tables regenerated from {path.name}, the per-seed rows as recorded; the "
              "IQM over seeds and the success intervals over the episodes recomputed by "
              "`benchmarks/learning.py --from-csv`)"]
    log_folder.mkdir(parents=True, exist_ok=True)
    return write(results, header, log_folder)


def write(results, header, log_folder):
    rows = table_rows(results)
    aggregates = aggregate(results)
    md = markdown(rows, aggregates, header)
    print("\n" + md)
    with open(log_folder / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (log_folder / "results.md").write_text(md)
    results["aggregates"] = aggregates
    with open(log_folder / "results.yml", "w") as f:
        yaml.safe_dump(_plain(results), f, sort_keys=False)
    fig = plot_curves(results, log_folder / "learning_curves.png")
    profiles = plot_profiles(results, log_folder / "profiles.png")
    print(f"results: {log_folder}/results.{{csv,md,yml}}, {fig}, {profiles}")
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
