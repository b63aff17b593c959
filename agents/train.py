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

import os
from typing import Any

# The pieces of a training run, by module (re-exported here, where the tests and older code
# import them): the command line and its checks (agents.train_args), the plan of a run
# (agents.experiment), the run folder (agents.run_folder), the session (agents.session) and
# its summary (agents.summary). Imports run one way: this CLI -> agents.tune (a sweep) ->
# session -> experiment / summary -> train_args / run_folder -> SB3 glue (tests/test_structure.py).
from agents.env_ids import DEFAULT_ENV, VEC_ENVS  # noqa: F401
from agents.experiment import prepare  # noqa: F401
from agents.run_folder import (  # noqa: F401
    LOCK_NAME,
    RunError,
    buffer_path,
    latest_model,
    lock_run_dir,
    model_zip_problem,
    next_run_dir,
    unlock_run_dir,
    vecnormalize_problem,
)
from agents.session import run_training, train  # noqa: F401
from agents.summary import print_summary  # noqa: F401
from agents.train_args import (  # noqa: F401
    ALGO_NAMES,
    CLI_RANGES,
    DEFAULT_EVAL_EPISODES,
    HP_RANGES,
    RESUME_KEEP,
    SEED_MAX,
    SWEEP_KEYS,
    HelpFormatter,
    build_parser,
    check_cli,
    check_device,
    check_hyperparams,
    check_log_folder,
    command_name,
    prog_name,
)

_HelpFormatter = HelpFormatter  # the name a test uses


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Parse the command line (no torch import before: ``--help`` is quick), then train or
    sweep with output that survives a closed pipe or terminal."""
    args = build_parser().parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, args.threads)))
    from agents.interrupts import pipe_safe_output

    with pipe_safe_output():
        if args.optimize:
            from agents.tune import optimize

            return optimize(args)
        return train(args)


if __name__ == "__main__":
    main()
