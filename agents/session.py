"""The training session of a plan (:func:`agents.experiment.prepare`): the run folder opened
and locked, the env, the model (new or loaded) and the callbacks set up, ``model.learn``, the
final save and the summary (:mod:`agents.summary`); :func:`train` from parsed arguments,
:func:`run_training` for a plan (a sweep's trials, :mod:`agents.tune`)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.experiment import prepare
from agents.hyperparams import split
from agents.lazy_envs import find_vecnormalize, is_multi, make_venv, quiet_load
from agents.run_folder import (
    RunError,
    buffer_path,
    create_run_dir,
    env_name,
    latest_model,
    lock_run_dir,
    plain,
    read_mapping,
    remove_run_dir,
    remove_stale_temp_files,
    tensorboard_dir,
    unlock_run_dir,
    vecnormalize_problem,
)
from agents.summary import final_evaluation, finite, print_summary, run_summary, stop_reason
from agents.train_args import SWEEP_KEYS, command_name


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

    from agents.interrupts import INTERRUPTS

    try:
        plan = prepare(args)
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from None
    torch.set_num_threads(plan["args"].threads)
    INTERRUPTS.install()
    try:
        return run_training(plan, INTERRUPTS)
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


def run_training(plan: dict[str, Any], interrupts, extra_callbacks=None) -> dict[str, Any]:
    """Set up, train, save and evaluate the run of ``plan`` (:func:`prepare`); return the summary.

    ``extra_callbacks(eval_cb)`` (optional) returns callbacks that run after the evaluation
    callback ``eval_cb`` (None without evaluations), e.g. a sweep's trial reporter; one with a
    ``stop_reason`` string set names the rule that ended the run in the summary.
    """
    from agents.run_files import track_manifest, untrack_manifest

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
    stopped_by = stop_reason(signame if interrupted else None, budget, eval_cb, model, args,
                              callbacks)
    summary = run_summary(args, run_dir, model, start_steps, wall, interrupted, budget,
                           stopped_by, eval_cb)
    if not interrupts.requested and args.summary_episodes > 0:
        try:
            with interrupts.abortable():
                summary["final_evaluation"] = final_evaluation(model, venv, args,
                                                                _normalize_kwargs(hp))
        except KeyboardInterrupt:
            print("\nfinal evaluation skipped (interrupted)", flush=True)
    from agents.run_files import write_file, yaml_writer

    write_file(run_dir / "summary.yml", yaml_writer(plain(finite(summary))))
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
    from agents.run_files import file_problem, read_manifest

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
    from agents.run_files import write_files, yaml_writer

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
    from agents.run_files import file_problem, read_manifest, write_files, yaml_writer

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
    )
    from agents.run_files import save_model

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
    from agents.run_files import file_problem, read_manifest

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


def _save(model, run_dir: Path, env_id: str, keep_buffer: bool) -> list[Path]:
    """The final save: replay buffer (``keep_buffer``: ``--save-replay-buffer`` of an
    off-policy run) and VecNormalize statistics, then the model zip (the last one moved into
    place), all crash-safe and with signals deferred. Without the buffer, a
    ``replay_buffer.pkl`` of an earlier session (it belongs to an older model) is removed."""
    from agents.interrupts import INTERRUPTS
    from agents.run_files import (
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
