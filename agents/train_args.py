"""The command line of ``train.py`` / ``formation-train``: the parser (:func:`build_parser`),
the names it answers to, and the range checks of the command-line values (:data:`CLI_RANGES`),
of the merged hyperparameters (:data:`HP_RANGES`) and of a resumed run's ``args.yml``; none of
it imports torch or SB3."""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from agents.env_ids import DEFAULT_ENV, VEC_ENVS
from agents.lazy_envs import check_residual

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


def evaluate_command() -> str:
    """The evaluation command that goes with :func:`command_name`: the console script beside
    ``formation-train``, the module beside ``python train.py``."""
    return "formation-evaluate" if prog_name() == "formation-train" else "python -m agents.evaluate"


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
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
        formatter_class=HelpFormatter,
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
    _add_session_arguments(p)
    _add_sweep_arguments(p)
    return p


def _add_session_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of the session (device, resume, files, budget, output) beside the run's."""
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


def check_saved_args(saved: dict, path: Path) -> None:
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
