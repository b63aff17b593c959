"""A run's plan before anything is written (:func:`prepare`): the arguments and
hyperparameters of a new run (recipe, ``-params``, a sweep's trial) or of a resumed one (its
locked run folder's ``args.yml`` / ``config.yml``), checked, with the env built once."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from agents.hyperparams import (
    load_hyperparams,
    merge_env_kwargs,
    parse_key_values,
    set_dotted,
    split,
    validate,
)
from agents.lazy_envs import check_residual, is_goal, make_raw_venv, resolve_vec_env
from agents.run_folder import (
    RunError,
    lock_run_dir,
    next_run_dir,
    read_mapping,
    unlock_run_dir,
)
from agents.train_args import (
    DEFAULT_EVAL_EPISODES,
    RESUME_KEEP,
    SEED_MAX,
    check_cli,
    check_device,
    check_hyperparams,
    check_log_folder,
    check_saved_args,
)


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
    from agents.run_files import RunFileError, check_run_files

    try:
        check_run_files(run_dir, ["args.yml", "config.yml"])
    except RunFileError as err:
        raise RunError(f"--resume: {err}") from None
    saved = read_mapping(run_dir / "args.yml")
    check_saved_args(saved, run_dir / "args.yml")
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
