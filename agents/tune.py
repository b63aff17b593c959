"""Hyperparameter sweeps: ``python train.py --algo sac --optimize`` runs an Optuna study.

rl-baselines3-zoo's flags (``--n-trials``, ``--n-jobs``, ``--storage``, ``--study-name``,
``--sampler``, ``--pruner``, ``--n-startup-trials``; ``-n`` is each trial's step budget) over the
search space ``configs/search/<algo>.yml`` (:func:`load_space`), with the ``tune`` extra
(``pip install -c constraints.txt -e ".[tune]"``).

* **Trials.** Trial ``k`` draws the space's values (TPE, the first ``--n-startup-trials`` at
  random), lays them over the recipe and ``-params`` and trains an ordinary ``train.py`` run in
  ``<log-folder>/<algo>/<study>/trial_<k>/`` (same files, resumable and evaluable like any run)
  with seed ``study seed + k`` (the study seed is the first worker's ``--seed``, default 0), so
  the trial reproduces. ``--trial-minutes`` is each trial's wall-time budget.
* **Value.** Every evaluation (``--eval-freq``) is reported as :func:`objective`: the success
  rate plus the mean return squashed into (0, 1) and divided by the number of evaluation
  episodes, so that one more success outranks any return. The median pruner stops a trial whose
  evaluation falls below the median of earlier trials' at the same step (not during the first
  ``--n-startup-trials`` trials nor the first third of the budget); a pruned run folder is
  saved and complete. The trial's value is that of its best evaluation (the one
  ``best_model.zip`` holds), the way ``train.py`` ranks models.
* **Storage.** By default an Optuna journal file ``<log-folder>/<algo>/<study>/optuna.journal``
  (no server; several processes on one machine can share it); ``--storage URL`` takes any RDB
  URL (``postgresql+psycopg://user@host:5432/db``) for workers on many machines, each with its
  own ``--n-trials``. ``optuna-dashboard <journal file or URL>`` shows the study.
* **Result.** After its trials each worker writes the study's best trial as a ready recipe
  block, ``<study folder>/best_<algo>.yml`` (``configs/<algo>.yml`` format, ``env_kwargs``
  included), and prints it with the ``train.py`` command that reproduces the trial.
* **Interrupts.** Ctrl-C (or SIGTERM) stops the current trial's training at the next env step,
  saves its run folder (as ``train.py`` does), records the trial as failed (it did not run its
  budget) and ends the study cleanly; the best recipe so far is still written. A third Ctrl-C
  outside a file write aborts (exit status 130).
* **Failures.** A worker none of whose trials ran (every one failed: refused values, no
  evaluation) writes what it can and exits with status 1 and a one-line summary.
* Trials never save their replay buffer (``--save-replay-buffer`` is ignored here).
"""

from __future__ import annotations

import argparse
import copy
import math
import re
import shlex
import socket
import time
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.callbacks import BaseCallback

from agents.experiment import prepare
from agents.hyperparams import load_search_space, parse_key_values, search_space_path
from agents.run_folder import env_name, plain
from agents.session import run_training
from agents.train_args import SEED_MAX, SWEEP_KEYS, check_cli, command_name

#: Study names: they name the study's folder under ``<log-folder>/<algo>/``, so no path.
STUDY_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")

#: Mean returns are squashed by ``tanh(return / RETURN_SCALE)``; the returns of this task's
#: evaluations run from about -10,000 (untrained) to +1,500 (solved, little fuel).
RETURN_SCALE = 1000.0

#: ``(attribute, flag, test, allowed)`` of the sweep's numeric flags.
SWEEP_RANGES = (
    ("n_trials", "--n-trials", lambda v: v >= 1, "an integer >= 1"),
    ("n_jobs", "--n-jobs", lambda v: v >= 1, "an integer >= 1"),
    ("n_startup_trials", "--n-startup-trials", lambda v: v >= 0, "an integer >= 0"),
    ("trial_minutes", "--trial-minutes", lambda v: v is None or (math.isfinite(v) and v > 0),
     "a number of minutes > 0"),
    ("sampler_seed", "--sampler-seed", lambda v: v is None or 0 <= v <= SEED_MAX,
     f"an integer in [0, {SEED_MAX}]"),
)

#: Fields of a search-space entry: a categorical ``choices``, or a numeric range.
_ENTRY_FIELDS = {"choices", "low", "high", "log", "step"}


class TrialFailed(Exception):
    """A trial that could not run (its values were refused, or no evaluation came out)."""


class TrialInterrupted(Exception):
    """Ctrl-C / SIGTERM during a trial: its run folder is saved and the study ends."""


def _optuna():
    try:
        import optuna
    except ModuleNotFoundError:
        raise SystemExit('error: --optimize needs Optuna: pip install -c constraints.txt -e '
                         '".[tune]"') from None
    return optuna


# --- the search space ---------------------------------------------------------------------------
def load_space(algo: str, env_id: str, path: str | Path | None = None) -> dict[str, dict]:
    """The checked search space: ``{dotted path: entry}`` where an entry is either
    ``{choices: [v, ...]}`` (scalars) or ``{choices: {name: value, ...}}`` (Optuna stores the
    name; a value may be a list, e.g. ``net_arch``), or ``{low: a, high: b}`` with optional
    ``log: true`` and ``step`` (integers when ``low`` and ``high`` both are). ``ValueError``
    names the file and entry of anything else."""
    source = Path(path) if path else search_space_path(algo)
    space = load_search_space(algo, env_id, path=source)
    for key, entry in space.items():
        _check_entry(entry, f"{source}: {key}")
    return space


def _check_entry(entry, where: str) -> None:
    if not isinstance(entry, dict) or not entry or set(entry) - _ENTRY_FIELDS:
        raise ValueError(f"{where} must be a mapping of {sorted(_ENTRY_FIELDS)}, got {entry!r}")
    if "choices" in entry:
        choices = entry["choices"]
        if set(entry) != {"choices"} or not isinstance(choices, list | dict) or not choices:
            raise ValueError(f"{where}: choices must be a non-empty list or mapping (and alone), "
                             f"got {entry!r}")
        scalars = choices if isinstance(choices, list) else list(choices)
        if not all(v is None or isinstance(v, bool | int | float | str) for v in scalars):
            raise ValueError(f"{where}: list choices must be numbers or strings (name list "
                             f"values in a mapping), got {choices!r}")
        return
    low, high = entry.get("low"), entry.get("high")
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (low, high))
    if not numbers or not low < high:
        raise ValueError(f"{where}: low and high must be numbers with low < high, got {entry!r}")
    if entry.get("log") and low <= 0:
        raise ValueError(f"{where}: a log range needs low > 0, got {low!r}")
    step = entry.get("step")
    if step is not None and (entry.get("log") or not isinstance(step, int | float) or step <= 0):
        raise ValueError(f"{where}: step must be a number > 0 (and not with log), got {step!r}")


def sample(trial, space: dict[str, dict]) -> dict[str, Any]:
    """The values of one trial: ``{dotted path: value}`` (Optuna's parameter names are the
    dotted paths)."""
    values = {}
    for key, entry in space.items():
        if "choices" in entry:
            choices = entry["choices"]
            names = list(choices)
            picked = trial.suggest_categorical(key, names)
            values[key] = choices[picked] if isinstance(choices, dict) else picked
        elif isinstance(entry["low"], int) and isinstance(entry["high"], int) and isinstance(
                entry.get("step", 1), int):
            values[key] = trial.suggest_int(key, entry["low"], entry["high"],
                                            step=entry.get("step", 1), log=entry.get("log", False))
        else:
            values[key] = trial.suggest_float(key, float(entry["low"]), float(entry["high"]),
                                              step=entry.get("step"), log=entry.get("log", False))
    return values


def fixed_paths(space: dict[str, dict], args: argparse.Namespace) -> list[str]:
    """The entries of ``space`` that ``-params`` or ``--env-kwargs`` already set: those keep the
    given value in every trial."""
    overrides = parse_key_values(args.hyperparams, "-params")
    env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    fixed = []
    for key in space:
        path = key.split(".")
        if _has_path(overrides, path) or (path[0] == "env_kwargs"
                                          and _has_path(env_kwargs, path[1:])):
            fixed.append(key)
    return fixed


def _has_path(mapping: dict, path: list[str]) -> bool:
    """Whether ``mapping`` sets ``path`` or a non-mapping on the way to it."""
    node: Any = mapping
    for key in path:
        if not isinstance(node, dict):
            return True
        if key not in node:
            return False
        node = node[key]
    return bool(path)


# --- the objective ------------------------------------------------------------------------------
def objective(success: float, mean_return: float, n_episodes: int) -> float:
    """The value Optuna maximises for an evaluation of ``n_episodes`` episodes: ``success`` (the
    success rate, a multiple of 1 / n_episodes) plus ``0.5 (1 + tanh(return / RETURN_SCALE))``
    / (n_episodes + 1), a term in (0, 1 / n_episodes): a higher success rate always wins, the
    return breaks ties (as ``train.py`` ranks models)."""
    success = 0.0 if not math.isfinite(success) else float(success)
    squashed = 0.5 * (1.0 + math.tanh(float(mean_return) / RETURN_SCALE))
    return success + squashed / (n_episodes + 1)


class TrialReporter(BaseCallback):
    """After each new evaluation of ``eval_cb`` (runs after it), report :func:`objective` to the
    Optuna ``trial`` at the current step and stop the run when the pruner says so
    (``stop_reason`` then names it for the run's summary)."""

    def __init__(self, trial, eval_cb, verbose: int = 0):
        super().__init__(verbose)
        self.trial, self.eval_cb = trial, eval_cb
        self._seen = 0
        self.pruned = False
        self.stop_reason: str | None = None

    def _on_step(self) -> bool:
        n = len(self.eval_cb.evaluations_timesteps)
        if n == self._seen:
            return True
        self._seen = n
        _, (success, mean_return) = self.eval_cb.ranking(n - 1)
        value = objective(success, mean_return, self.eval_cb.n_eval_episodes)
        self.trial.report(value, int(self.num_timesteps))
        if self.trial.should_prune():
            self.pruned = True
            self.stop_reason = (f"pruned (trial {self.trial.number}: value {value:.4f} below the "
                                f"median at {self.num_timesteps} steps)")
            return False
        return True


def trial_value(summary: dict[str, Any], n_eval: int) -> tuple[float, float, float]:
    """``(value, success, return)`` of a finished trial: its best evaluation, else the final
    evaluation of its summary (``TrialFailed`` when it has neither)."""
    if "best_eval_success" in summary:
        success, mean_return, n = (summary["best_eval_success"], summary["best_eval_return"],
                                   n_eval)
    elif "final_evaluation" in summary:
        final = summary["final_evaluation"]
        success, mean_return, n = final["success_rate"], final["return"], final["episodes"]
    else:
        raise TrialFailed("no evaluation (set --eval-freq below -n, or --summary-episodes > 0)")
    return objective(success, mean_return, n), float(success), float(mean_return)


# --- the study ----------------------------------------------------------------------------------
class Sweep:
    """One worker's part of a study: the parsed command line, the search space and the study
    folder; :meth:`run_trial` is Optuna's objective."""

    def __init__(self, args: argparse.Namespace, space: dict[str, dict], study_dir: Path,
                 base_seed: int, interrupts):
        self.base = {k: copy.deepcopy(v) for k, v in vars(args).items() if k not in SWEEP_KEYS}
        self.base["max_minutes"] = args.trial_minutes or args.max_minutes
        self.base["save_replay_buffer"] = False  # 174 MB a trial folder: never
        self.ran: list[int] = []  # trials of this worker that trained (complete or pruned)
        self.failed: list[tuple[int, str]] = []  # (trial, why) of those that could not
        self.space, self.study_dir = space, study_dir
        self.base_seed, self.interrupts = base_seed, interrupts

    def trial_args(self, number: int) -> argparse.Namespace:
        """The ``train.py`` arguments of trial ``number`` (its seed: study seed + number)."""
        args = argparse.Namespace(**copy.deepcopy(self.base))
        args.seed = (self.base_seed + number) % (SEED_MAX + 1)
        return args

    def run_trial(self, trial) -> float:
        try:
            value = self._run_trial(trial)
        except TrialFailed as err:
            self.failed.append((trial.number, (str(err).splitlines() or [""])[0][:300]))
            raise
        except _optuna().TrialPruned:
            self.ran.append(trial.number)
            raise
        self.ran.append(trial.number)
        return value

    def _run_trial(self, trial) -> float:
        optuna = _optuna()
        if self.interrupts.requested:  # a signal between two trials: start no new one
            trial.study.stop()
            raise TrialInterrupted("interrupted before the trial started")
        args = self.trial_args(trial.number)
        values = sample(trial, self.space)
        try:
            plan = prepare(args, sampled=values)
        except (ValueError, FileNotFoundError) as err:
            raise TrialFailed(str(err)) from None
        plan["run_dir"], plan["fixed_run_dir"] = self.study_dir / f"trial_{trial.number}", True
        trial.set_user_attr("run_dir", str(plan["run_dir"]))
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("seed", args.seed)
        trial.set_user_attr("hyperparams", plain(plan["hp"]))
        trial.set_user_attr("command", reproduce_flags(args, self.base))
        reporters: list[TrialReporter] = []

        def extra(eval_cb):
            if eval_cb is not None:
                reporters.append(TrialReporter(trial, eval_cb))
            return reporters

        self.interrupts.saved = False
        try:
            summary = run_training(plan, self.interrupts, extra_callbacks=extra)
        except SystemExit as err:  # a one-line refusal of the model (the sampled values)
            raise TrialFailed(str(err.code)) from None
        trial.set_user_attr("stopped_by", summary["stopped_by"])
        trial.set_user_attr("timesteps", summary["timesteps"])
        if summary["interrupted"]:
            trial.study.stop()
            raise TrialInterrupted(f"{plan['run_dir']} saved at {summary['timesteps']} steps")
        value, success, mean_return = trial_value(summary, args.eval_episodes)
        trial.set_user_attr("success", success)
        trial.set_user_attr("return", mean_return)
        if reporters and reporters[0].pruned:
            raise optuna.TrialPruned(reporters[0].stop_reason)
        return value


def reproduce_flags(args: argparse.Namespace, base: dict[str, Any]) -> list[str]:
    """The ``train.py`` flags besides ``-conf`` that rerun a trial of ``args`` (its recipe block
    holds the hyperparameters, the step budget and ``n_envs``)."""
    flags = ["--algo", args.algo, "--env", args.env, "--seed", str(args.seed),
             "--eval-freq", str(args.eval_freq), "--eval-episodes", str(args.eval_episodes),
             "--stop-success", f"{args.stop_success:g}", "--stop-patience",
             str(args.stop_patience), "--summary-episodes", str(args.summary_episodes),
             "--save-freq", str(args.save_freq)]
    if base.get("vec_env", "auto") != "auto":
        flags += ["--vec-env", base["vec_env"]]
    if base.get("env_kwargs"):
        flags += ["--env-kwargs", *base["env_kwargs"]]
    if args.max_minutes:
        flags += ["--max-minutes", f"{args.max_minutes:g}"]
    return flags


def open_study(args: argparse.Namespace, study_dir: Path, budget: int):
    """Create or join the study (sampler, pruner, storage of the command line; the pruner waits
    for the first third of the trials' step ``budget``); the study's algo, env and seed are
    recorded by its first worker and checked by the others."""
    optuna = _optuna()
    sampler = (optuna.samplers.TPESampler(n_startup_trials=args.n_startup_trials,
                                          seed=args.sampler_seed)
               if args.sampler == "tpe" else optuna.samplers.RandomSampler(seed=args.sampler_seed))
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=args.n_startup_trials,
                                          n_warmup_steps=budget // 3)
              if args.pruner == "median" else optuna.pruners.NopPruner())
    study = optuna.create_study(storage=make_storage(args.storage, study_dir),
                                study_name=args.study_name, sampler=sampler, pruner=pruner,
                                direction="maximize", load_if_exists=True)
    mine = {"algo": args.algo, "env": args.env, "seed": max(args.seed, 0)}
    for key, value in mine.items():
        if key not in study.user_attrs:
            study.set_user_attr(key, value)
        elif key != "seed" and study.user_attrs[key] != value:
            raise SystemExit(f"error: study {args.study_name!r} sweeps --{key} "
                             f"{study.user_attrs[key]}, not {value}")
    return study


def make_storage(storage: str | None, study_dir: Path):
    """An RDB URL as it is (heartbeats mark a dead worker's trial failed), else an Optuna
    journal file: ``storage`` as a path, or ``<study folder>/optuna.journal``."""
    optuna = _optuna()
    if storage and "://" in storage:
        return _rdb_storage(optuna, storage)
    from optuna.storages.journal import JournalFileBackend

    path = Path(storage) if storage else study_dir / "optuna.journal"
    path.parent.mkdir(parents=True, exist_ok=True)
    return optuna.storages.JournalStorage(JournalFileBackend(str(path)))


#: Tries to open an RDB storage: workers started together on an empty database race to create
#: Optuna's tables, and all but one see a duplicate-key error once.
RDB_TRIES = 5


def _rdb_storage(optuna, url: str):
    """``RDBStorage(url)`` (heartbeats mark a dead worker's trial failed), tried again after the
    error of a worker that lost the race to create the tables."""
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    for attempt in range(RDB_TRIES - 1):
        try:
            return optuna.storages.RDBStorage(url, heartbeat_interval=60, grace_period=180)
        except (IntegrityError, ProgrammingError):
            time.sleep(1.0 + attempt)
    return optuna.storages.RDBStorage(url, heartbeat_interval=60, grace_period=180)


def check_sweep(args: argparse.Namespace) -> None:
    """``ValueError`` naming the first sweep flag out of range (and the train.py flags)."""
    if args.resume:
        raise ValueError("--optimize starts new trials; it cannot be used with --resume")
    check_study_name(args.study_name)
    check_cli(args)
    for attr, flag, test, allowed in SWEEP_RANGES:
        value = getattr(args, attr)
        ok = value is None or (isinstance(value, int | float) and not isinstance(value, bool))
        if not ok or not test(value):
            raise ValueError(f"{flag} must be {allowed}, got {value!r}")


def check_study_name(name: str) -> None:
    """A study name names a folder under ``<log-folder>/<algo>/``: letters, digits, ``_``,
    ``.`` and ``-``, starting with a letter or digit, no ``..`` (``ValueError`` otherwise)."""
    if not isinstance(name, str) or not STUDY_NAME.fullmatch(name) or ".." in name:
        raise ValueError(f"--study-name must be 1-100 of A-Z a-z 0-9 _ . - starting with a "
                         f"letter or digit, without '..', got {name!r}")


def write_best(study, args: argparse.Namespace, study_dir: Path) -> Path | None:
    """Write the study's best trial as ``<study folder>/best_<algo>.yml`` (a recipe block keyed
    by the env id) and print it with its command; None while no trial has completed."""
    from agents.run_files import write_file

    try:
        best = study.best_trial
    except ValueError:
        print(f"study {study.study_name}: no completed trial yet, no best recipe", flush=True)
        return None
    path = study_dir / f"best_{args.algo}.yml"
    command = shlex.join([*shlex.split(command_name()), "-conf", str(path),
                          *best.user_attrs["command"]])
    header = [
        f"# The best trial of Optuna study {study.study_name!r}: trial {best.number}, value "
        f"{best.value:.4f} (success {best.user_attrs.get('success', float('nan')):.0%}, "
        f"return {best.user_attrs.get('return', float('nan')):.1f})",
        f"# run folder {best.user_attrs['run_dir']} on {best.user_attrs.get('host', '?')}",
        "# sampled: " + ", ".join(f"{k}={v!r}" for k, v in best.params.items()),
        f"# reproduce: {command}",
        "# n_timesteps is the trial's step budget: raise it (or pass -n) for a full run",
    ]
    block = {args.env: best.user_attrs["hyperparams"]}
    text = "\n".join(header) + "\n" + yaml.safe_dump(block, sort_keys=False)
    write_file(path, lambda f: f.write(text.encode()))
    print(f"\nbest of study {study.study_name!r} ({len(study.trials)} trials): trial "
          f"{best.number}, value {best.value:.4f}\n  recipe block: {path}\n  reproduce: "
          f"{command}", flush=True)
    return path


def optimize(args: argparse.Namespace):
    """``train.py --optimize``: run this worker's ``--n-trials`` trials of the study, then write
    the best recipe; return the study. Bad flags are one-line ``SystemExit`` errors."""
    import torch

    from agents.interrupts import INTERRUPTS

    optuna = _optuna()
    args.study_name = args.study_name or f"{args.algo}_{env_name(args.env)}"
    try:
        check_sweep(args)
        space = load_space(args.algo, args.env, args.search_space)
        for key in fixed_paths(space, args):
            print(f"search space: {key} is fixed by -params / --env-kwargs")
            del space[key]
        study_dir = Path(args.log_folder) / args.algo / args.study_name
        sweep = Sweep(args, space, study_dir, max(args.seed, 0), INTERRUPTS)
        budget = _check_first_trial(sweep, optuna)
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from None
    study = open_study(args, study_dir, budget)
    sweep.base_seed = int(study.user_attrs["seed"])
    torch.set_num_threads(args.threads)
    print(f"study {args.study_name!r} in {study_dir} ({len(study.trials)} trials so far); "
          f"searching {', '.join(space) or 'nothing'}", flush=True)
    INTERRUPTS.install()
    try:
        study.optimize(sweep.run_trial, n_trials=args.n_trials, n_jobs=args.n_jobs,
                       catch=(TrialFailed, TrialInterrupted))
    except KeyboardInterrupt:
        print(f"\naborted ({INTERRUPTS.count} x {INTERRUPTS.signame or 'SIGINT'}); the study "
              "keeps every finished trial", flush=True)
        raise SystemExit(130) from None
    finally:
        INTERRUPTS.restore()
    write_best(study, args, study_dir)
    if sweep.failed and not sweep.ran and not INTERRUPTS.requested:
        number, why = sweep.failed[-1]
        raise SystemExit(f"error: study {args.study_name!r}: all {len(sweep.failed)} trial(s) of "
                         f"this worker failed (trial {number}: {why})")
    return study


def _check_first_trial(sweep: Sweep, optuna) -> int:
    """Refuse a space whose values the recipe cannot take before the study exists: the first
    choice / low end of every entry through :func:`agents.experiment.prepare` (nothing is
    written); return the trials' step budget."""
    params = {k: (next(iter(e["choices"])) if "choices" in e else e["low"])
              for k, e in sweep.space.items()}
    plan = prepare(sweep.trial_args(0),
                   sampled=sample(optuna.trial.FixedTrial(params), sweep.space))
    return int(plan["args"].n_timesteps)

