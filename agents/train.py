"""Train an agent on the formation-flying env: the CLI behind ``python train.py``.

rl-baselines3-zoo's flags and run layout, with hyperparameters from ``configs/<algo>.yml``
(see :mod:`agents.hyperparams`). Each run gets its own folder ``<log-folder>/<algo>/<env>_<N>/``:

=============================== =================================================================
``<env>.zip``                   the final model (also written on Ctrl-C / SIGTERM / SIGHUP and
                                when training fails with an exception)
``best_model.zip``              the best model by evaluation (``evaluations.npz`` beside it)
``rl_model_<steps>_steps.zip``  periodic checkpoints (``--save-freq``)
``replay_buffer.pkl``           with ``--save-replay-buffer`` (off-policy algorithms): the replay
                                buffer at the end (and the newest checkpoint's
                                ``rl_model_replay_buffer_<steps>_steps.pkl``)
``vecnormalize.pkl``            VecNormalize statistics (``best_model_vecnormalize.pkl`` and the
                                checkpoints' ``rl_model_vecnormalize_<steps>_steps.pkl`` too)
``config.yml``, ``args.yml``    the hyperparameters used and the command-line arguments
``*monitor.csv``                the Monitor CSV (one per session; resumes add ``resume<k>.``)
``tb/``                         TensorBoard events (reward terms, success rate, errors; another
                                place with ``-tb DIR``, none with ``-tb ""``)
``summary.yml``                 the final evaluation
``manifest.json``               the size and SHA-256 of each file above (checked on resume)
``.train.lock``                 the lock of the process that trains in the folder
=============================== =================================================================

Every file is written crash-safe: to a hidden temporary name in the run folder, then moved
into place with ``os.replace`` (:func:`agents.callbacks.write_files`), so each file is either the
previous complete version or the new one, never a half-written one.

``--resume RUN`` continues a run from its newest *loadable* model (the final model or the newest
checkpoint; a damaged zip is skipped with a one-line note) with its step count, VecNormalize
statistics and replay buffer (when the run saves it, ``--save-replay-buffer``; else it starts
empty); ``-n`` then sets the new *total*. A run whose config normalises but whose statistics
file is missing or damaged is refused unless ``--fresh-normalization``.

Run folders are checked before anything in them is unpickled: ``config.yml``, ``args.yml``, the
model zip, its VecNormalize statistics and replay buffer must match the size and SHA-256 that
``manifest.json`` records (:func:`agents.callbacks.check_run_files`; a one-line error
otherwise); a damaged ``evaluations.npz`` is reported in one line and the resumed run starts
its evaluation history afresh (its next evaluation may then replace ``best_model.zip``). The
manifest catches damage, not malice: the zips and ``.pkl`` files are pickles, and **loading a
run folder from someone else runs their code**, like any pickle. One process at a time trains
in a run folder: it holds an exclusive lock (``fcntl.flock`` on ``.train.lock``, released when
the process ends, however it ends) and a second ``--resume`` of the same run is refused with
the holder's pid.

``--optimize`` runs a hyperparameter sweep of such runs instead (:mod:`agents.tune`).

Ctrl-C, SIGTERM and SIGHUP (a closed terminal or SSH session;
:class:`agents.callbacks.Interrupts`) only set a flag; nothing is raised inside SB3, torch or
pickle:

* the first one stops training at the next env-step boundary (a gradient update or an
  evaluation under way finishes first), then the replay buffer, the VecNormalize statistics
  and the model are saved and the run ends normally: exit status 0, ``stopped_by:
  interrupted (Ctrl-C)`` (or ``SIGTERM``) in ``summary.yml``, no final evaluation;
* a second one is only acknowledged. While files are being written (a checkpoint, the best
  model, ``evaluations.npz``, the final save, ``summary.yml``) any number of signals is just
  counted, so no file is ever left half-written, and after the final save they are only
  counted too (during the final evaluation of a finished run one skips the evaluation);
* a third one outside a file write aborts at once: no final save, exit status 130; the run
  folder keeps every file completed before and ``--resume`` continues from the newest
  checkpoint (or the final model of an earlier session).

Output never ends a run: once stdout or stderr fails (``| tee`` or ``| head`` ended first, the
terminal is gone) the rest of it goes to ``/dev/null``
(:func:`agents.callbacks.pipe_safe_output`). An exception inside ``model.learn`` (an env or
worker failure, a bug) still saves the run (the model zip, its statistics and buffer), prints
one line saying so and is raised again (exit status 1).

``SubprocVecEnv`` workers ignore SIGINT and SIGTERM (Ctrl-C in a terminal reaches the whole
process group; they end with the trainer). SIGKILL ends the process unconditionally; at worst
a hidden ``.<name>.<pid>.tmp`` is left beside the previous, intact file (the next ``--resume``
removes it).

The command-line values and the merged hyperparameters are range-checked (:data:`CLI_RANGES`,
:data:`HP_RANGES`) and the env is built once before the run folder is created, so a rejected
value is a one-line error and leaves no folder behind.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.env_ids import DEFAULT_ENV, VEC_ENVS
from agents.hyperparams import (
    load_hyperparams,
    merge_env_kwargs,
    parse_key_values,
    set_dotted,
    split,
    validate,
)
from agents.run_folder import (  # noqa: F401  (model_zip_problem: re-exported)
    RunError,
    buffer_path,
    create_run_dir,
    env_name,
    latest_model,
    lock_run_dir,
    model_zip_problem,
    next_run_dir,
    plain,
    read_mapping,
    remove_run_dir,
    remove_stale_temp_files,
    unlock_run_dir,
    vecnormalize_problem,
)


# torch, SB3 and the env modules are imported on first use, after the command line is parsed:
# ``--help`` and a refused flag answer at once instead of after seconds of imports.
def _lazy(module: str, name: str):
    def call(*args, **kwargs):
        import importlib

        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"``{module}.{name}`` (imported on the first call)."
    return call


find_vecnormalize = _lazy("agents.envs", "find_vecnormalize")
is_goal = _lazy("agents.envs", "is_goal")
is_multi = _lazy("agents.envs", "is_multi")
make_raw_venv = _lazy("agents.envs", "make_raw_venv")
make_venv = _lazy("agents.envs", "make_venv")
quiet_load = _lazy("agents.envs", "quiet_load")
resolve_vec_env = _lazy("agents.envs", "resolve_vec_env")
check_residual = _lazy("agents.residual", "check_residual")

#: ``agents.envs.DEFAULT_ENV`` and ``VEC_ENVS``, and the names of ``agents.ALGOS`` (repeated
#: here so that the parser needs no import of torch; a test keeps them equal).
ALGO_NAMES = ("a2c", "ddpg", "ppo", "sac", "td3", "tqc")

#: Arguments a resumed run takes from the new command line, not from the run's ``args.yml``.
RESUME_KEEP = ("progress", "device", "threads", "verbose", "max_minutes", "summary_episodes",
               "stop_success", "stop_patience", "fresh_normalization")


def prog_name() -> str:
    """The name the user ran: ``train.py`` or ``formation-train`` (the parser's prog)."""
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return "train.py" if name in ("", "-c", "__main__.py") else name


def command_name() -> str:
    """The command to type again: ``python train.py`` (as it was given) or
    ``formation-train`` (closing hints, the sweep's reproduce line)."""
    name = prog_name()
    if name.endswith(".py"):
        given = sys.argv[0] if sys.argv and sys.argv[0].endswith(name) else name
        return f"python {given}"
    return name


def _evaluate_command() -> str:
    """The evaluation command that goes with :func:`command_name`: the console script beside
    ``formation-train``, the module beside ``python train.py``."""
    return "formation-evaluate" if prog_name() == "formation-train" else "python -m agents.evaluate"


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults in the help, except where the help says its default itself (or
    there is none to say)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog_name(),
        description="Train an SB3 agent on the formation-flying env (rl-zoo style). A run "
                    "folder holds pickles (model zips, .pkl files): resuming or evaluating "
                    "one from someone else runs their code.",
        formatter_class=_HelpFormatter,
    )
    p.add_argument("--algo", default="sac", choices=ALGO_NAMES, help="RL algorithm")
    p.add_argument("--env", default=DEFAULT_ENV, help="environment id")
    p.add_argument("-n", "--n-timesteps", type=int, default=-1,
                   help=f"total env steps, in [1, {N_MAX:.0e}] (-1: the config's n_timesteps)")
    p.add_argument("--seed", type=int, default=-1,
                   help="random seed in [0, 2**31 - 1] (-1: drawn at random)")
    p.add_argument("-f", "--log-folder", default="logs", help="root of the run folders")
    p.add_argument("--eval-freq", type=int, default=50_000,
                   help="evaluate every this many env steps, > 0 (-1: never)")
    p.add_argument("--eval-episodes", type=int, default=-1,
                   help="episodes per evaluation, >= 1 (-1: the recipe's eval_episodes, else "
                        "20; FormationMulti6DOF-v0: formations, each a success when all its "
                        "followers are)")
    p.add_argument("--stop-success", type=float, default=0.95,
                   help="stop once this success rate in [0, 1] was reached in --stop-patience "
                        "consecutive evaluations (0: train for the full -n budget)")
    p.add_argument("--stop-patience", type=int, default=2,
                   help="consecutive evaluations at --stop-success that end the run, >= 1")
    p.add_argument("--save-freq", type=int, default=50_000,
                   help="checkpoint every this many env steps, > 0 (-1: never)")
    p.add_argument("--n-envs", type=int, default=-1,
                   help="parallel envs, > 0 (-1: the config's)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default="auto",
                   help="VecEnv kind; auto: batched for Formation envs, else dummy")
    p.add_argument("--env-kwargs", nargs="*", default=None, metavar="KEY:VALUE",
                   help="env keyword arguments; values are YAML (task:{success_position: 0.5})")
    p.add_argument("-params", "--hyperparams", nargs="*", default=None, metavar="KEY:VALUE",
                   help="hyperparameter overrides; YAML values (policy_kwargs:{net_arch: [32]})")
    p.add_argument("-conf", "--conf-file", default=None,
                   help="hyperparameter YAML file (default: configs/<algo>.yml)")
    p.add_argument("--device", default="cpu",
                   help="torch device: cpu, cuda, cuda:<k>, mps or auto (cuda where there is "
                        "one); a GPU that is not there is an error, not a silent cpu")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads, >= 1 (more than one was 10-50x slower on a shared "
                        "2-core box)")
    p.add_argument("--resume", default=None, metavar="RUN",
                   help="continue the run in folder RUN (its step count, buffer, statistics; "
                        "its files are checked against its manifest.json first, but loading "
                        "someone else's run folder runs their code, like any pickle)")
    p.add_argument("--save-replay-buffer", action="store_true",
                   help="off-policy algorithms: save the replay buffer with the final model "
                        "and the newest checkpoint, so that --resume continues it (large: "
                        "buffer_size transitions, 174 MB for the SAC recipe; default: off, as "
                        "in rl-zoo; a resume then starts it empty). Kept on by a resume of a "
                        "run that had it")
    p.add_argument("-tb", "--tensorboard-log", default=None, metavar="DIR",
                   help="TensorBoard folder (default: the run folder's tb/; \"\": no "
                        "TensorBoard logs)")
    p.add_argument("--fresh-normalization", action="store_true",
                   help="with --resume: start new VecNormalize statistics when the run's are "
                        "missing or damaged (default: refuse to resume)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar with ETA (default: when stderr is a terminal)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop (and save) after this much wall time, > 0")
    p.add_argument("--summary-episodes", type=int, default=10,
                   help="episodes of the final evaluation, >= 0 (0: none)")
    p.add_argument("--verbose", type=int, default=1, help="0: quiet, 1: SB3's tables")
    _add_sweep_arguments(p)
    return p


#: The fields of the sweep's flags (:func:`_add_sweep_arguments`): not written to ``args.yml``.
SWEEP_KEYS = ("optimize", "n_trials", "n_jobs", "storage", "study_name", "trial_minutes",
              "sampler", "pruner", "n_startup_trials", "sampler_seed", "search_space")


def _add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """rl-baselines3-zoo's flags of a hyperparameter sweep (:mod:`agents.tune`; the ``tune``
    extra). ``-n`` is then each trial's step budget."""
    g = p.add_argument_group("hyperparameter sweep (--optimize; pip install -e \".[tune]\")")
    g.add_argument("-optimize", "--optimize", "--optimize-hyperparameters", dest="optimize",
                   action="store_true", help="run an Optuna study over configs/search/<algo>.yml")
    g.add_argument("--n-trials", type=int, default=10, help="trials this worker runs, >= 1")
    g.add_argument("--n-jobs", type=int, default=1,
                   help="trials run at once in threads of this process, >= 1 (Optuna's n_jobs; "
                        "start more worker processes on the same --storage instead)")
    g.add_argument("--storage", default=None, metavar="URL",
                   help="Optuna storage: an RDB URL (postgresql+psycopg://user@host/db, "
                        "sqlite:///file.db) or a journal file path (default: "
                        "<log-folder>/<algo>/<study-name>/optuna.journal)")
    g.add_argument("--study-name", default=None,
                   help="the study (default: <algo>_<env>); workers on one study share it")
    g.add_argument("--trial-minutes", type=float, default=None,
                   help="wall-time budget of each trial in minutes, > 0 (default: none)")
    g.add_argument("--sampler", choices=("tpe", "random"), default="tpe", help="Optuna sampler")
    g.add_argument("--pruner", choices=("median", "none"), default="median",
                   help="prune a trial whose evaluation falls below the median of earlier "
                        "trials' at the same step")
    g.add_argument("--n-startup-trials", type=int, default=5,
                   help="trials sampled at random and never pruned before TPE and the pruner "
                        "start, >= 0")
    g.add_argument("--sampler-seed", type=int, default=None,
                   help="seed of the sampler (default: random; give each worker its own)")
    g.add_argument("--search-space", default=None, metavar="FILE",
                   help="search-space YAML (default: configs/search/<algo>.yml)")


# --- value checks -----------------------------------------------------------------------------
def _is_int(v) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _number(v) -> float | None:
    """``v`` as a float if it is a finite number (or a string YAML left unparsed, ``1e-3``)."""
    if isinstance(v, bool | np.bool_):
        return None
    if isinstance(v, str):
        try:
            v = float(v)
        except ValueError:
            return None
    if isinstance(v, int | float | np.integer | np.floating) and math.isfinite(float(v)):
        return float(v)
    return None


def _int_in(lo, hi=None, minus_one=False):
    def test(v):
        return _is_int(v) and ((minus_one and v == -1) or (v >= lo and (hi is None or v <= hi)))

    return test


def _real(lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, optional=False):
    def test(v):
        if v is None:
            return optional
        x = _number(v)
        if x is None:
            return False
        return (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)

    return test


SEED_MAX = 2**31 - 1
#: The largest step budget ``-n`` takes (int64-safe, and far beyond any run).
N_MAX = 10**12
#: Episodes per training evaluation where neither ``--eval-episodes`` nor the recipe's
#: ``eval_episodes`` says.
DEFAULT_EVAL_EPISODES = 20

#: ``(attribute, flag, test, allowed)``: the range of each numeric command-line value. Checked
#: before anything is written; ``args.yml`` of a resumed run is checked against it too.
CLI_RANGES = (
    ("n_timesteps", "-n", _int_in(1, N_MAX, minus_one=True),
     f"an integer in [1, {N_MAX:.0e}], or -1 (the config's)"),
    ("n_envs", "--n-envs", _int_in(1, minus_one=True), "a positive integer, or -1 (the config's)"),
    ("seed", "--seed", _int_in(0, SEED_MAX, minus_one=True),
     f"an integer in [0, {SEED_MAX}], or -1 (random)"),
    ("eval_freq", "--eval-freq", _int_in(1, minus_one=True), "a positive integer, or -1 (never)"),
    ("save_freq", "--save-freq", _int_in(1, minus_one=True), "a positive integer, or -1 (never)"),
    ("eval_episodes", "--eval-episodes", _int_in(1, minus_one=True),
     "an integer >= 1, or -1 (the recipe's)"),
    ("summary_episodes", "--summary-episodes", _int_in(0), "an integer >= 0"),
    ("stop_success", "--stop-success", _real(0.0, 1.0), "a number in [0, 1] (0: never stop early)"),
    ("stop_patience", "--stop-patience", _int_in(1), "an integer >= 1"),
    ("threads", "--threads", _int_in(1), "an integer >= 1"),
    ("max_minutes", "--max-minutes", _real(0.0, lo_open=True, optional=True),
     "a number of minutes > 0"),
)


#: Fields of ``args.yml`` where any value <= 0 means "never" (as before these checks existed).
_NEVER_IF_NOT_POSITIVE = ("eval_freq", "save_freq")


def check_cli(args: argparse.Namespace) -> None:
    """Raise ``ValueError`` naming the first command-line value out of its range."""
    for attr, flag, test, allowed in CLI_RANGES:
        value = getattr(args, attr, None)
        if attr == "max_minutes" and value is None:
            continue
        if not test(value):
            raise ValueError(f"{flag} must be {allowed}, got {value!r}")


def _schedule(positive: bool = True):
    """A number > 0 or ``lin_<number > 0>`` (a linear schedule)."""

    def test(v):
        if isinstance(v, str) and v.startswith("lin_"):
            v = v[4:]
        x = _number(v)
        return x is not None and x > 0

    return test


def _train_freq(v) -> bool:
    if isinstance(v, list | tuple):
        return (len(v) == 2 and _int_in(1)(v[0]) and v[1] in ("step", "episode"))
    return _int_in(1)(v)


def _ent_coef(v) -> bool:
    if isinstance(v, str) and v.startswith("auto"):
        return v == "auto" or (v.startswith("auto_") and _real(0.0, lo_open=True)(v[5:]))
    return _real(0.0)(v)


_COUNT = (_int_in(1), "an integer >= 1")

#: ``key: (test, allowed)``: the ranges of the numeric hyperparameters (the recipe merged with
#: ``-params``; a resumed run's ``config.yml``). Keys not listed are passed on unchecked.
HP_RANGES: dict[str, tuple[Any, str]] = {
    "n_timesteps": (_real(1.0), "a number of steps >= 1"),
    "n_envs": _COUNT,
    "eval_episodes": _COUNT,
    "batch_size": _COUNT,
    "buffer_size": _COUNT,
    "n_steps": _COUNT,
    "n_epochs": _COUNT,
    "policy_delay": _COUNT,
    "target_update_interval": _COUNT,
    "learning_starts": (_int_in(0), "an integer >= 0"),
    "top_quantiles_to_drop_per_net": (_int_in(0), "an integer >= 0"),
    "gradient_steps": (_int_in(1, minus_one=True),
                       "an integer >= 1, or -1 (as many as env steps)"),
    "train_freq": (_train_freq, "an integer >= 1 or [n >= 1, step|episode]"),
    "learning_rate": (_schedule(), "a number > 0 or lin_<number > 0>"),
    "clip_range": (_schedule(), "a number > 0 or lin_<number > 0>"),
    "gamma": (_real(0.0, 1.0, lo_open=True), "a number in (0, 1]"),
    "tau": (_real(0.0, 1.0, lo_open=True), "a number in (0, 1]"),
    "gae_lambda": (_real(0.0, 1.0), "a number in [0, 1]"),
    "ent_coef": (_ent_coef, "a number >= 0, auto or auto_<number > 0>"),
    "vf_coef": (_real(0.0), "a number >= 0"),
    "max_grad_norm": (_real(0.0, lo_open=True), "a number > 0"),
    "noise_std": (_real(0.0), "a number >= 0"),
    "target_policy_noise": (_real(0.0), "a number >= 0"),
    "target_noise_clip": (_real(0.0), "a number >= 0"),
}


def _layers(v) -> bool:
    return isinstance(v, list | tuple) and all(_int_in(1)(n) for n in v)


def _net_arch(v) -> bool:
    """SB3's ``net_arch``: a list of layer widths >= 1, or a mapping of such lists (``pi``,
    ``vf``, ``qf``)."""
    if isinstance(v, dict):
        return bool(v) and all(k in ("pi", "vf", "qf") and _layers(x) for k, x in v.items())
    return _layers(v)


def check_hyperparams(hp: dict[str, Any], source: str) -> None:
    """Raise ``ValueError`` naming ``source`` and the first hyperparameter out of range."""
    for key, (test, allowed) in HP_RANGES.items():
        if key in hp and not test(hp[key]):
            raise ValueError(f"{source}: {key} must be {allowed}, got {hp[key]!r}")
    policy_kwargs = hp.get("policy_kwargs")
    if isinstance(policy_kwargs, dict) and "net_arch" in policy_kwargs:
        if not _net_arch(policy_kwargs["net_arch"]):
            raise ValueError(f"{source}: policy_kwargs.net_arch must be a list of layer widths "
                             "(integers >= 1) or a mapping of pi / vf / qf to such lists, got "
                             f"{policy_kwargs['net_arch']!r}")


def check_device(device: str) -> None:
    """``ValueError`` for a ``--device`` torch does not know or this machine does not have
    (SB3 would fall back to the cpu without a word)."""
    import torch

    if device == "auto":
        return
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"--device must be cpu, cuda, cuda:<k>, mps or auto, got "
                         f"{device!r}") from None
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise ValueError(f"--device {device}: no CUDA GPU is available here (use --device "
                             "cpu, or auto for a GPU where there is one)")
        if dev.index is not None and dev.index >= count:
            raise ValueError(f"--device {device}: this machine has {count} CUDA GPU(s), "
                             f"cuda:0 to cuda:{count - 1}")
    elif dev.type == "mps":
        if not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
            raise ValueError(f"--device {device}: MPS is not available here")
    elif dev.type != "cpu":
        raise ValueError(f"--device must be cpu, cuda, cuda:<k>, mps or auto, got {device!r}")


def check_log_folder(folder) -> None:
    """``-f`` must be a folder or a path that can become one (no file on the way)."""
    path = Path(folder)
    for part in (path, *path.parents):
        if part.exists():
            if not part.is_dir():
                what = "is a file" if part == path else f"is under {part}, a file"
                raise ValueError(f"-f {folder}: must be a folder; it {what}")
            return


def _probe_env(env_id: str, vec_env: str, env_kwargs: dict, source: str) -> int:
    """Build one env (nothing is written) so that rejected env kwargs fail before the run folder
    exists; return the action dimension."""
    kind = "dummy" if vec_env == "subproc" else vec_env
    try:
        venv = make_raw_venv(env_id, 1, kind, None, env_kwargs)
    except Exception as err:  # any env error is a bad argument here: one line, no traceback
        raise ValueError(f"{source}: env {env_id}: {type(err).__name__}: {err}") from None
    try:
        return int(np.prod(venv.action_space.shape))
    finally:
        venv.close()


def _check_saved_args(saved: dict, path: Path) -> None:
    """The fields of a run's ``args.yml`` that the resume uses; ``ValueError`` names the field."""
    from agents import ALGOS

    for key in ("algo", "env", "seed", "n_timesteps"):
        if key not in saved:
            raise ValueError(f"{path}: field {key!r} is missing")
    if saved["algo"] not in ALGOS:
        raise ValueError(f"{path}: field algo is {saved['algo']!r}, not one of "
                         f"{', '.join(sorted(ALGOS))}")
    if not isinstance(saved["env"], str) or not saved["env"]:
        raise ValueError(f"{path}: field env must be an env id, got {saved['env']!r}")
    if not isinstance(saved.get("env_kwargs"), dict | type(None)):
        raise ValueError(f"{path}: field env_kwargs must be a mapping, "
                         f"got {saved['env_kwargs']!r}")
    if "vec_env" in saved and saved["vec_env"] not in VEC_ENVS:
        raise ValueError(f"{path}: field vec_env is {saved['vec_env']!r}, not one of "
                         f"{', '.join(VEC_ENVS)}")
    for attr, _, test, allowed in CLI_RANGES:
        if attr in _NEVER_IF_NOT_POSITIVE:  # older runs wrote 0 for "never": any integer
            test, allowed = _is_int, "an integer"
        if attr in saved and attr not in RESUME_KEEP and not test(saved[attr]):
            raise ValueError(f"{path}: field {attr} must be {allowed}, got {saved[attr]!r}")
    if "residual" in saved:
        saved["residual"] = check_residual(saved["residual"], f"{path}: field residual")


# --- the run ----------------------------------------------------------------------------------
def prepare(args: argparse.Namespace, sampled: dict[str, Any] | None = None) -> dict[str, Any]:
    """Resolve and check the arguments and hyperparameters of a new or resumed run; nothing is
    written (``ValueError`` / ``FileNotFoundError`` with a one-line message).

    ``sampled`` (a sweep's trial, :mod:`agents.tune`) maps dotted paths (``gamma``,
    ``policy_kwargs.net_arch``, ``env_kwargs.reward.guidance_max_speed``) to values laid over
    the recipe and ``-params`` of a new run.
    """
    from agents import ALGOS

    check_cli(args)
    check_device(args.device)
    if args.resume:
        return _prepare_resume(args)
    check_log_folder(args.log_folder)

    cli_env_kwargs = parse_key_values(args.env_kwargs, "--env-kwargs")
    hp = load_hyperparams(args.algo, args.env, path=args.conf_file,
                          scenario=cli_env_kwargs.get("scenario"))
    overrides = parse_key_values(args.hyperparams, "-params")
    if isinstance(overrides.get("env_kwargs"), dict) and isinstance(hp.get("env_kwargs"), dict):
        overrides["env_kwargs"] = merge_env_kwargs(hp["env_kwargs"], overrides["env_kwargs"])
    hp.update(overrides)
    for dotted, value in (sampled or {}).items():
        set_dotted(hp, dotted, value)
    if args.n_timesteps > 0:
        hp["n_timesteps"] = args.n_timesteps
    if args.n_envs > 0:
        hp["n_envs"] = args.n_envs
    source = (f"{args.conf_file or f'configs/{args.algo}.yml'} (with -params"
              + (f" and the trial's {', '.join(sampled)})" if sampled else ")"))
    validate(hp, args.algo, ALGOS[args.algo], source)
    check_hyperparams(hp, source)
    if args.seed < 0:
        args.seed = int(np.random.default_rng().integers(SEED_MAX))
    args.env_kwargs = merge_env_kwargs(hp.get("env_kwargs"), cli_env_kwargs)
    args.residual = check_residual(hp.get("residual"), f"{source}: residual")
    args.vec_env = resolve_vec_env(args.vec_env, args.env)
    args.n_timesteps = int(float(hp.get("n_timesteps", 100_000)))
    args.n_envs = int(hp.get("n_envs", 1))
    if args.eval_episodes < 0:
        args.eval_episodes = int(hp.get("eval_episodes", DEFAULT_EVAL_EPISODES))
    n_actions = _probe_env(args.env, args.vec_env, args.env_kwargs,
                           "--env-kwargs (over the recipe's env_kwargs)")
    try:
        _, kwargs = split(hp, n_actions)  # builds schedules, torch classes, action noise
        if is_goal(args.env):
            _check_goal_extractor(kwargs, args.env_kwargs)
    except (ValueError, TypeError, AttributeError) as err:
        raise ValueError(f"{source}: {err}") from None
    run_dir = next_run_dir(args.log_folder, args.algo, args.env)
    return {"args": args, "hp": hp, "run_dir": run_dir, "resume": False}


def _check_goal_extractor(kwargs: dict, env_kwargs: dict | None) -> None:
    """The goal env's GoalFeaturesExtractor must use the env's scales and guidance field
    (``agents.goal.check_extractor_kwargs``; ``ValueError`` naming both fields)."""
    from agents.goal import check_extractor_kwargs
    from formation_env.envs.goal import goal_config

    env_kwargs = {k: v for k, v in (env_kwargs or {}).items()
                  if k not in ("render_mode", "max_episode_steps")}  # not config fields
    config = goal_config(env_kwargs.pop("scenario", "default"), **env_kwargs)
    check_extractor_kwargs(kwargs.get("policy_kwargs"), config)


def _prepare_resume(args: argparse.Namespace) -> dict[str, Any]:
    """The plan of a resume; takes the run folder's lock first (held in ``plan["lock"]``, released
    on an error), then checks ``config.yml`` and ``args.yml`` against ``manifest.json``."""
    run_dir = Path(args.resume)
    for name in ("args.yml", "config.yml"):
        if not (run_dir / name).is_file():
            raise ValueError(f"--resume {run_dir}: not a run folder (no {name})")
    lock = lock_run_dir(run_dir)
    try:
        plan = _prepare_resume_locked(args, run_dir)
    except BaseException:
        unlock_run_dir(lock)
        raise
    plan["lock"] = lock
    return plan


def _prepare_resume_locked(args: argparse.Namespace, run_dir: Path) -> dict[str, Any]:
    from agents import ALGOS
    from agents.callbacks import RunFileError, check_run_files

    try:
        check_run_files(run_dir, ["args.yml", "config.yml"])
    except RunFileError as err:
        raise RunError(f"--resume: {err}") from None
    saved = read_mapping(run_dir / "args.yml")
    _check_saved_args(saved, run_dir / "args.yml")
    hp = read_mapping(run_dir / "config.yml")
    for key in RESUME_KEEP:
        saved[key] = getattr(args, key)
    # sticky: a resume keeps saving the buffer of a run that did (a run from before the flag
    # did when it has a replay_buffer.pkl); the flag turns it on
    had = saved.get("save_replay_buffer")
    if had is None:
        had = (run_dir / "replay_buffer.pkl").is_file()
    saved["save_replay_buffer"] = bool(had) or bool(getattr(args, "save_replay_buffer", False))
    if getattr(args, "tensorboard_log", None) is not None:  # else the run's own
        saved["tensorboard_log"] = args.tensorboard_log
    if args.n_timesteps > 0:
        saved["n_timesteps"] = args.n_timesteps
        hp["n_timesteps"] = args.n_timesteps
    run_args = argparse.Namespace(**{**vars(args), **saved})
    run_args.resume = str(run_dir)
    if run_args.eval_episodes < 0:  # an args.yml written before the field was resolved
        run_args.eval_episodes = int(hp.get("eval_episodes", DEFAULT_EVAL_EPISODES))
    source = f"{run_dir / 'config.yml'}"
    validate(hp, run_args.algo, ALGOS[run_args.algo], source)
    check_hyperparams(hp, source)
    run_args.vec_env = resolve_vec_env(run_args.vec_env, run_args.env)
    _probe_env(run_args.env, run_args.vec_env, run_args.env_kwargs or {},
               f"{run_dir / 'args.yml'}: env_kwargs")
    return {"args": run_args, "hp": hp, "run_dir": run_dir, "resume": True}


def _log_interval(algo: str, kwargs: dict, n_envs: int) -> int:
    from agents import OFF_POLICY

    if algo in OFF_POLICY:
        return max(4, n_envs)  # episodes; all envs end together on a time limit
    n_steps = kwargs.get("n_steps", 2048 if algo == "ppo" else 5)
    return max(1, round(20_000 / (n_steps * n_envs)))  # iterations: a table every ~20 k steps


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Run training from parsed CLI arguments; return the summary dict.

    Bad arguments end in ``SystemExit`` with a one-line message (before anything is written);
    a third Ctrl-C ends it in ``SystemExit(130)`` (see the module docstring).
    """
    import torch

    from agents.callbacks import INTERRUPTS

    try:
        plan = prepare(args)
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from None
    torch.set_num_threads(plan["args"].threads)
    INTERRUPTS.install()
    try:
        return _train(plan, INTERRUPTS)
    except KeyboardInterrupt:
        run_dir = plan["run_dir"]
        what = (f"{run_dir} keeps the files completed before (--resume continues from the "
                "newest model in it)" if run_dir.is_dir() else "no run folder was kept")
        print(f"\naborted ({INTERRUPTS.count} x {INTERRUPTS.signame or 'SIGINT'}): no final "
              f"save; {what}", flush=True)
        raise SystemExit(130) from None
    finally:
        INTERRUPTS.restore()


def _normalize_kwargs(hp: dict) -> dict | None:
    normalize = hp.get("normalize", False)
    if not normalize:
        return None
    norm_kwargs = dict(normalize) if isinstance(normalize, dict) else {}
    if "gamma" in hp:
        norm_kwargs.setdefault("gamma", hp["gamma"])
    return norm_kwargs


def _train(plan: dict[str, Any], interrupts, extra_callbacks=None) -> dict[str, Any]:
    """Set up, train, save and evaluate the run of ``plan`` (:func:`prepare`); return the summary.

    ``extra_callbacks(eval_cb)`` (optional) returns callbacks that run after the evaluation
    callback ``eval_cb`` (None without evaluations), e.g. a sweep's trial reporter; one with a
    ``stop_reason`` string set names the rule that ended the run in the summary.
    """
    from agents.callbacks import track_manifest, untrack_manifest

    try:
        run_dir, created = _open_run_dir(plan)
        track_manifest(run_dir, new_run=not plan["resume"])
        return _train_locked(plan, interrupts, run_dir, created, extra_callbacks)
    finally:  # the run folder is free again
        if plan.get("run_dir") is not None:
            untrack_manifest(plan["run_dir"])
        unlock_run_dir(plan.pop("lock", None))


def _train_locked(plan, interrupts, run_dir: Path, created: list[Path],
                  extra_callbacks) -> dict[str, Any]:
    from agents import OFF_POLICY

    model, venv, callbacks, eval_cb, budget = _setup_or_exit(plan, run_dir, created)
    if extra_callbacks is not None:
        callbacks = [*callbacks, *extra_callbacks(eval_cb)]
    args, hp = plan["args"], plan["hp"]
    start_steps = model.num_timesteps
    keep_buffer = args.algo in OFF_POLICY and bool(getattr(args, "save_replay_buffer", False))
    try:
        wall = _learn(plan, model, venv, callbacks, interrupts)
    except KeyboardInterrupt:  # a third signal: abort without the final save
        raise
    except BaseException as err:  # anything else that ends learn: save, say so, raise again
        _save_after_error(model, run_dir, args, keep_buffer, err)
        _close(venv, eval_cb)
        raise
    interrupted, signame = interrupts.requested, interrupts.signame
    if interrupted:
        print(f"\ninterrupted at {model.num_timesteps} steps ({signame}): saving", flush=True)
    _save(model, run_dir, args.env, keep_buffer)
    interrupts.saved = True  # from now on a signal only skips the final evaluation
    stopped_by = _stop_reason(signame if interrupted else None, budget, eval_cb, model, args,
                              callbacks)
    summary = _run_summary(args, run_dir, model, start_steps, wall, interrupted, budget,
                           stopped_by, eval_cb)
    if not interrupts.requested and args.summary_episodes > 0:
        try:
            with interrupts.abortable():
                summary["final_evaluation"] = _final_evaluation(model, venv, args,
                                                                _normalize_kwargs(hp))
        except KeyboardInterrupt:
            print("\nfinal evaluation skipped (interrupted)", flush=True)
    from agents.callbacks import write_file, yaml_writer

    write_file(run_dir / "summary.yml", yaml_writer(plain(_finite(summary))))
    _close(venv, eval_cb)
    print_summary(summary)
    return summary


def _save_after_error(model, run_dir: Path, args, keep_buffer: bool, err: BaseException) -> None:
    """The final save after an exception ended ``model.learn``, with one line on stderr."""
    what = f"{type(err).__name__}: {err}".splitlines()[0][:200] if str(err) else type(
        err).__name__
    try:
        _save(model, run_dir, args.env, keep_buffer)
    except BaseException as save_err:  # say it, and let the first error through
        print(f"error: training failed ({what}); the final save failed too "
              f"({type(save_err).__name__}: {save_err}); {run_dir} keeps the files completed "
              "before", file=sys.stderr, flush=True)
        return
    print(f"error: training failed ({what}); saved {run_dir} at {model.num_timesteps} steps "
          f"({command_name()} --resume {run_dir} continues it)", file=sys.stderr, flush=True)


def _open_run_dir(plan: dict[str, Any]) -> tuple[Path, list[Path]]:
    """The run folder of ``plan`` and the folders created for it (none for a resume), locked
    (``plan["lock"]``, :func:`lock_run_dir`): the next ``<env>_<N>`` of a new run, or
    ``plan["run_dir"]`` itself when ``plan["fixed_run_dir"]`` (a sweep's trial folder; an
    existing one is an error). A resume's lock was taken by :func:`prepare`."""
    run_dir = plan["run_dir"]
    if plan["resume"]:
        if plan.get("lock") is None:
            try:
                plan["lock"] = lock_run_dir(run_dir)
            except RunError as err:
                raise SystemExit(f"error: {err}") from None
        remove_stale_temp_files(run_dir)
        return run_dir, []
    if plan.get("fixed_run_dir"):
        created = [d for d in (run_dir, *run_dir.parents) if not d.exists()]
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        try:
            run_dir.mkdir()
        except FileExistsError:
            raise SystemExit(f"error: run folder {run_dir} exists already") from None
        plan["lock"] = lock_run_dir(run_dir)
        return run_dir, created
    args = plan["args"]
    try:
        run_dir, created = create_run_dir(args.log_folder, args.algo, args.env)
    except OSError as err:  # a file on the way, no permission
        raise SystemExit(f"error: -f {args.log_folder}: cannot create the run folder "
                         f"({type(err).__name__}: {err})") from None
    plan["run_dir"] = run_dir
    plan["lock"] = lock_run_dir(run_dir)
    return run_dir, created


def _setup_or_exit(plan: dict[str, Any], run_dir: Path, created: list[Path]):
    """:func:`_setup`; a failure removes the new run folder and ends in a one-line
    ``SystemExit`` for bad arguments (other errors propagate)."""
    args, hp, resume = plan["args"], plan["hp"], plan["resume"]
    try:
        return _setup(args, hp, run_dir, resume)
    except BaseException as err:
        if not resume:  # nothing of value yet: leave no folder behind
            remove_run_dir(created)
        if isinstance(err, RunError):
            raise SystemExit(f"error: {err}") from None
        if isinstance(err, ValueError | TypeError | FileNotFoundError | AssertionError):
            where = (f"--resume {run_dir}" if resume else
                     f"cannot build the {args.algo} model (the recipe with -params)")
            raise SystemExit(f"error: {where}: {type(err).__name__}: {err}") from None
        raise


def _learn(plan: dict[str, Any], model, venv, callbacks: list, interrupts) -> float:
    """``model.learn`` for the steps left to the run's total (none once a stop was requested);
    return its wall time [s]."""
    from agents.callbacks import StoppableCallbackList

    args, hp, resume, run_dir = plan["args"], plan["hp"], plan["resume"], plan["run_dir"]
    algo, n_envs = args.algo, int(hp.get("n_envs", 1))
    _, kwargs = split(hp, int(np.prod(venv.action_space.shape)))
    progress = args.progress if args.progress is not None else sys.stderr.isatty()
    remaining = args.n_timesteps - model.num_timesteps
    t0 = time.perf_counter()
    print(f"run folder: {run_dir}  ({algo} on {args.env}, {n_envs} x {args.vec_env} env, "
          f"seed {args.seed}, {remaining} steps to go)", flush=True)
    if remaining > 0 and not interrupts.requested:
        model.learn(
            total_timesteps=remaining, callback=StoppableCallbackList(callbacks, interrupts),
            progress_bar=progress, reset_num_timesteps=not resume,
            tb_log_name=_tb_log_name(args, run_dir),
            log_interval=_log_interval(algo, kwargs, n_envs),
        )
    return time.perf_counter() - t0


def _run_summary(args, run_dir: Path, model, start_steps: int, wall: float, interrupted: bool,
                 budget, stopped_by: str, eval_cb) -> dict[str, Any]:
    """The fields of ``summary.yml`` known once the model is saved (``wall`` [s])."""
    steps_done = model.num_timesteps - start_steps
    summary: dict[str, Any] = {
        "run_dir": str(run_dir),
        "algo": args.algo,
        "env": args.env,
        "seed": args.seed,
        "timesteps": int(model.num_timesteps),
        "target_timesteps": int(args.n_timesteps),
        "session_steps": int(steps_done),
        "wall_time_s": round(wall, 1),
        "steps_per_s": round(steps_done / wall, 1) if wall > 0 else None,
        "interrupted": interrupted,
        "budget_reached": bool(budget and budget.reached),
        "stopped_by": stopped_by,
        "tensorboard_dir": tensorboard_dir(args, run_dir),
    }
    if eval_cb is not None and eval_cb.best_timestep is not None:
        summary["best_eval_success"] = eval_cb.best_key[0]
        summary["best_eval_return"] = eval_cb.best_key[1]
        summary["best_eval_timestep"] = eval_cb.best_timestep
        if eval_cb.evaluations_successes:
            summary["last_eval_success"] = float(np.mean(eval_cb.evaluations_successes[-1]))
    return summary


def _close(venv, eval_cb) -> None:
    """Close the training and evaluation envs (subprocess workers may be gone already)."""
    try:
        venv.close()
        if eval_cb is not None:
            eval_cb.eval_env.close()
    except (OSError, EOFError):  # a worker already gone
        pass


def _setup(args, hp: dict, run_dir: Path, resume: bool):
    """The training env, the model (new or loaded) and the callbacks; writes args/config."""
    session = 0
    if resume:
        session = 1 + sum(1 for _ in run_dir.glob("resume*.monitor.csv"))
    monitor = run_dir / ("monitor.csv" if session == 0 else f"resume{session}.monitor.csv")
    norm_kwargs = _normalize_kwargs(hp)
    model_path = vecnorm_path = None
    if resume:
        model_path, vecnorm_path = _resume_sources(args, run_dir, norm_kwargs)
    residual = getattr(args, "residual", None)
    _transition_memory_off_if_unused(hp)
    venv = make_venv(args.env, int(hp.get("n_envs", 1)), args.vec_env,
                     args.seed + 7919 * session, args.env_kwargs, monitor_file=monitor,
                     normalize=norm_kwargs, normalize_path=vecnorm_path, residual=residual)
    if resume:
        model = _load_model(args, hp, run_dir, venv, model_path)
    else:
        model = _new_model(args, hp, run_dir, venv)
    model.verbose = args.verbose
    callbacks, eval_cb, budget = _callbacks(args, hp, run_dir, resume, session, norm_kwargs,
                                            venv.num_envs)
    return model, venv, callbacks, eval_cb, budget


def _transition_memory_off_if_unused(hp: dict) -> None:
    """The goal envs remember their last steps' reward inputs for stock ``HerReplayBuffer``
    (``formation_env.envs.goal.TRANSITIONS``, up to ~450 MB); a run whose buffer keeps the
    infos itself does not need that."""
    from agents.hyperparams import named_class

    cls = hp.get("replay_buffer_class")
    if cls is None:
        return
    if isinstance(cls, str):
        cls = named_class("replay_buffer_class", cls)
    from agents.goal import FormationHerReplayBuffer

    if cls is FormationHerReplayBuffer or (hp.get("replay_buffer_kwargs") or {}).get(
            "copy_info_dict"):
        from formation_env.envs.goal import TRANSITIONS

        TRANSITIONS.resize(0)


def _resume_sources(args, run_dir: Path, norm_kwargs: dict | None) -> tuple[Path, Path | None]:
    """The model a resume loads and its VecNormalize file (None: start new statistics, or
    :class:`RunError` when the run normalises and ``--fresh-normalization`` was not given)."""
    from agents.callbacks import file_problem, read_manifest

    model_path, vecnorm_path = latest_model(run_dir, args.env)
    # the size and hash first: a file that differs from the manifest is never unpickled
    problem = file_problem(run_dir, vecnorm_path.name, read_manifest(run_dir))
    problem = f"damaged ({problem})" if problem else vecnormalize_problem(vecnorm_path)
    if problem is None:
        return model_path, vecnorm_path
    if norm_kwargs is not None and not args.fresh_normalization:
        raise RunError(
            f"--resume {run_dir}: the run normalises (config.yml: normalize) but "
            f"{vecnorm_path.name}, the statistics of {model_path.name}, is {problem}; "
            "restore it, or pass --fresh-normalization to start new statistics")
    if norm_kwargs is not None:
        print(f"resume: {vecnorm_path.name} is {problem}; --fresh-normalization: "
              "starting new VecNormalize statistics")
    return model_path, None


def _new_model(args, hp: dict, run_dir: Path, venv):
    """A new model of the recipe; writes ``config.yml`` and ``args.yml``."""
    from agents import ALGOS
    from agents.callbacks import write_files, yaml_writer

    settings, kwargs = split(hp, int(np.prod(venv.action_space.shape)))
    model = ALGOS[args.algo](settings["policy"], venv, seed=args.seed, device=args.device,
                             tensorboard_log=tensorboard_dir(args, run_dir),
                             verbose=args.verbose, **kwargs)
    write_files([(run_dir / "config.yml", yaml_writer(plain(hp))),
                 (run_dir / "args.yml", yaml_writer(plain({
                     **{k: v for k, v in vars(args).items() if k not in SWEEP_KEYS},
                     "run_dir": str(run_dir)})))])
    return model


def _load_model(args, hp: dict, run_dir: Path, venv, model_path: Path):
    """The resumed model with its replay buffer (off-policy; an empty one when it does not
    match the model or is damaged); the new total goes into ``config.yml`` and ``args.yml``."""
    from agents import ALGOS, OFF_POLICY
    from agents.callbacks import file_problem, read_manifest, write_files, yaml_writer

    with quiet_load():
        model = ALGOS[args.algo].load(str(model_path), env=venv, device=args.device,
                                      tensorboard_log=tensorboard_dir(args, run_dir))
    if args.algo in OFF_POLICY:
        _load_buffer(model, run_dir, model_path, args.save_replay_buffer,
                     read_manifest(run_dir), file_problem)
    print(f"resume: {model_path} at {model.num_timesteps} steps -> {args.n_timesteps}")
    # the new total becomes the run's target for a later --resume
    saved = read_mapping(run_dir / "args.yml")
    saved["n_timesteps"] = hp["n_timesteps"] = int(args.n_timesteps)
    saved["save_replay_buffer"] = bool(args.save_replay_buffer)
    if getattr(args, "tensorboard_log", None) is not None:
        saved["tensorboard_log"] = args.tensorboard_log
    write_files([(run_dir / "config.yml", yaml_writer(plain(hp))),
                 (run_dir / "args.yml", yaml_writer(plain(saved)))])
    return model


def _load_buffer(model, run_dir: Path, model_path: Path, saving: bool, manifest,
                 file_problem) -> None:
    """Load the replay buffer saved with ``model_path`` (checked against the manifest before it
    is unpickled); one line when it starts empty instead."""
    buffer = buffer_path(run_dir, model_path)
    if not buffer.is_file():
        why = ("the run does not save it (--save-replay-buffer)" if not saving else
               f"no {buffer.name} beside {model_path.name}")
        print(f"resume: replay buffer starts empty: {why}")
        return
    problem = file_problem(run_dir, buffer.name, manifest)
    if problem is not None:
        print(f"resume: replay buffer starts empty: {buffer.name} is damaged ({problem})")
        return
    try:
        model.load_replay_buffer(str(buffer))
    except Exception as err:  # a damaged pickle: train on, with an empty buffer
        print(f"resume: replay buffer starts empty: {buffer.name} is damaged "
              f"({type(err).__name__}: {err})")


def tensorboard_dir(args, run_dir: Path) -> str | None:
    """Where TensorBoard logs go: ``-tb DIR``, else the run folder's ``tb/``; None for
    ``-tb ""``."""
    tb = getattr(args, "tensorboard_log", None)
    if tb is None:
        return str(run_dir / "tb")
    return str(tb) or None


def _tb_log_name(args, run_dir: Path) -> str:
    """SB3's name of the TensorBoard run (``SAC`` in the run's own ``tb/``; under a shared
    ``-tb DIR`` also the algo and run folder, ``sac_Formation6DOF-v0_3``)."""
    if getattr(args, "tensorboard_log", None) is None:
        return args.algo.upper()
    return f"{args.algo}_{run_dir.name}"


def _callbacks(args, hp: dict, run_dir: Path, resume: bool, session: int,
               norm_kwargs: dict | None, rows: int):
    """The run's callbacks (episode statistics, evaluation, checkpoints, wall-time budget),
    the evaluation callback and the budget (None where not asked for). ``rows``: the training
    VecEnv's envs, whose steps the frequencies count (n_envs formations x followers for
    FormationMulti6DOF-v0)."""
    from agents.callbacks import (
        AtomicCheckpointCallback,
        EpisodeInfoCallback,
        SuccessEvalCallback,
        WallTimeLimit,
        save_model,
    )

    callbacks = [EpisodeInfoCallback()]
    eval_cb = None
    if args.eval_freq > 0:
        n_eval = max(1, args.eval_episodes)
        eval_env = make_venv(args.env, n_eval, args.vec_env, args.seed + 10_000 + session,
                             args.env_kwargs, normalize=norm_kwargs, training=False,
                             residual=getattr(args, "residual", None))
        stop = getattr(args, "stop_success", 0.0) or 0.0
        # several followers: one episode per follower row, success of the whole formation
        multi = is_multi(args.env)
        eval_cb = SuccessEvalCallback(
            eval_env, n_eval_episodes=eval_env.num_envs if multi else n_eval,
            success_key="formation_success" if multi else "is_success",
            eval_freq=max(args.eval_freq // rows, 1),
            best_model_save_path=str(run_dir), log_path=str(run_dir), deterministic=True,
            stop_success=stop if stop > 0 else None,
            patience=getattr(args, "stop_patience", 2), verbose=args.verbose, warn=False,
            save_fn=save_model,
        )
        if resume:
            _restore_evaluations(eval_cb, run_dir)
        callbacks.append(eval_cb)
    if args.save_freq > 0:
        from agents import OFF_POLICY

        callbacks.append(AtomicCheckpointCallback(
            max(args.save_freq // rows, 1), str(run_dir), name_prefix="rl_model",
            save_vecnormalize=True, verbose=0,
            save_replay_buffer=bool(getattr(args, "save_replay_buffer", False))
            and args.algo in OFF_POLICY,
        ))
    budget = None
    if args.max_minutes:
        budget = WallTimeLimit(60.0 * args.max_minutes)
        callbacks.append(budget)
    return callbacks, eval_cb, budget


def _restore_evaluations(eval_cb, run_dir: Path) -> None:
    """The evaluation history of a resumed run; a damaged ``evaluations.npz`` (it differs from
    the manifest, or does not load) is said in one line and the history starts afresh."""
    from agents.callbacks import file_problem, read_manifest

    path = run_dir / "evaluations.npz"
    problem = file_problem(run_dir, path.name, read_manifest(run_dir))
    if problem is None:
        problem = eval_cb.restore(path)
    else:
        problem = f"damaged ({problem})"
    if problem is not None:
        eval_cb.forget_history()
        print(f"resume: {path.name} is {problem}; the evaluation history starts afresh (the "
              "next evaluation may replace best_model.zip)")


def _stop_reason(signame, budget, eval_cb, model, args, callbacks=()) -> str:
    """Which rule ended the session: the one-line answer of the end summary."""
    if signame:
        return f"interrupted ({'Ctrl-C' if signame == 'SIGINT' else signame})"
    if eval_cb is not None and eval_cb.stopped_by_success:
        episodes = (f"{eval_cb.eval_env.num_formations} formations"
                    if eval_cb.success_key == "formation_success"
                    else f"{eval_cb.n_eval_episodes} episodes")
        return (f"solved: success >= {eval_cb.stop_success:.0%} in {eval_cb.patience} "
                f"consecutive evaluations of {episodes}")
    if budget is not None and budget.reached:
        return f"time budget (--max-minutes {args.max_minutes:g})"
    if model.num_timesteps >= args.n_timesteps:
        return f"step budget (-n {args.n_timesteps})"
    for callback in callbacks:
        if getattr(callback, "stop_reason", None):
            return callback.stop_reason
    return "callback"


def _finite(d):
    if isinstance(d, dict):
        return {k: _finite(v) for k, v in d.items()}
    if isinstance(d, float) and not np.isfinite(d):
        return None
    return d


def _save(model, run_dir: Path, env_id: str, keep_buffer: bool) -> list[Path]:
    """The final save: replay buffer (``keep_buffer``: ``--save-replay-buffer`` of an
    off-policy run) and VecNormalize statistics, then the model zip (the last one moved into
    place), all crash-safe and with signals deferred. Without the buffer, a
    ``replay_buffer.pkl`` of an earlier session (it belongs to an older model) is removed."""
    from agents.callbacks import (
        INTERRUPTS,
        model_writer,
        remove_files,
        replay_buffer_writer,
        vecnormalize_writer,
        write_files,
    )

    files = []
    if keep_buffer and getattr(model, "replay_buffer", None) is not None:
        files.append((run_dir / "replay_buffer.pkl", replay_buffer_writer(model)))
    vecnorm = find_vecnormalize(model.get_env())
    if vecnorm is not None:
        files.append((run_dir / "vecnormalize.pkl", vecnormalize_writer(vecnorm)))
    files.append((run_dir / f"{env_name(env_id)}.zip", model_writer(model)))
    write_files(files)
    if not keep_buffer and (run_dir / "replay_buffer.pkl").exists():
        with INTERRUPTS.deferred():
            remove_files([run_dir / "replay_buffer.pkl"])
    return [path for path, _ in files]


def _final_evaluation(model, train_env, args, norm_kwargs) -> dict:
    from agents.evaluate import evaluate

    venv = make_venv(args.env, args.summary_episodes, args.vec_env, args.seed + 20_000,
                     args.env_kwargs, normalize=norm_kwargs, training=False,
                     residual=getattr(args, "residual", None))
    train_norm, eval_norm = find_vecnormalize(train_env), find_vecnormalize(venv)
    if train_norm is not None and eval_norm is not None and hasattr(train_norm, "obs_rms"):
        eval_norm.obs_rms = train_norm.obs_rms  # (none when norm_obs is off)
    summary, _, _ = evaluate(model, venv)
    venv.close()
    return summary


def print_summary(summary: dict) -> None:
    """The one-screen report at the end of a run."""
    from agents.evaluate import format_summary

    s = summary
    lines = [
        "",
        "=" * 78,
        f"{s['algo']} on {s['env']}: {s['timesteps']} / {s['target_timesteps']} steps"
        + f" -- stopped by {s['stopped_by']}",
        f"  this session: {s['session_steps']} steps in {s['wall_time_s']:.0f} s "
        f"({s['steps_per_s']} steps/s)",
    ]
    if "best_eval_return" in s:
        line = (f"  best model (success, then return): success {s['best_eval_success']:.0%}, "
                f"return {s['best_eval_return']:.1f} at {s['best_eval_timestep']} steps")
        if s.get("last_eval_success") is not None:
            line += f"; last evaluation success {s['last_eval_success']:.0%}"
        lines.append(line)
    if "final_evaluation" in s:
        lines.append(format_summary("  final model", s["final_evaluation"]))
    run_dir = Path(s["run_dir"])
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in run_dir.iterdir()
                   if not p.name.startswith(("rl_model_", ".")))
    n_ckpt = len(list(run_dir.glob("rl_model_*_steps.zip")))
    lines += [
        f"  files in {run_dir}/: " + ", ".join(names) + f" and {n_ckpt} checkpoint(s)",
        f"  evaluate: {_evaluate_command()} {run_dir}",
        f"  resume:   {command_name()} --resume {run_dir} [-n TOTAL]",
    ]
    if s.get("tensorboard_dir"):
        lines.append(f"  curves:   tensorboard --logdir {s['tensorboard_dir']}")
    lines += [
        "=" * 78,
    ]
    print("\n".join(lines), flush=True)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Parse the command line (no torch import before: ``--help`` is quick), then train or
    sweep with output that survives a closed pipe or terminal."""
    args = build_parser().parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, args.threads)))
    from agents.callbacks import pipe_safe_output

    with pipe_safe_output():
        if args.optimize:
            from agents.tune import optimize

            return optimize(args)
        return train(args)


if __name__ == "__main__":
    main()
