"""Train an agent on the formation-flying env: the CLI behind ``python train.py``.

rl-baselines3-zoo's flags and run layout, with hyperparameters from ``configs/<algo>.yml``
(see :mod:`agents.hyperparams`). Each run gets its own folder ``<log-folder>/<algo>/<env>_<N>/``:

=============================== =================================================================
``<env>.zip``                   the final model (also written on Ctrl-C / SIGTERM)
``best_model.zip``              the best model by evaluation (``evaluations.npz`` beside it)
``rl_model_<steps>_steps.zip``  periodic checkpoints (``--save-freq``)
``replay_buffer.pkl``           off-policy algorithms: the replay buffer at the end / interrupt
``vecnormalize.pkl``            VecNormalize statistics (``best_model_vecnormalize.pkl`` and the
                                checkpoints' ``rl_model_vecnormalize_<steps>_steps.pkl`` too)
``config.yml``, ``args.yml``    the hyperparameters used and the command-line arguments
``*monitor.csv``                the Monitor CSV (one per session; resumes add ``resume<k>.``)
``tb/``                         TensorBoard events (reward terms, success rate, errors)
``summary.yml``                 the final evaluation
=============================== =================================================================

``--resume RUN`` continues a run from its latest model (final or newest checkpoint) with its
step count, VecNormalize statistics and replay buffer; ``-n`` then sets the new *total*.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.envs import (
    DEFAULT_ENV,
    VEC_ENVS,
    find_vecnormalize,
    make_venv,
    quiet_load,
    resolve_vec_env,
)
from agents.hyperparams import (
    load_hyperparams,
    merge_env_kwargs,
    parse_key_values,
    split,
    validate,
)
from agents.residual import check_residual

RESUME_KEEP = ("progress", "device", "threads", "verbose", "max_minutes", "summary_episodes",
               "stop_success", "stop_patience")


def build_parser() -> argparse.ArgumentParser:
    from agents import ALGOS

    p = argparse.ArgumentParser(
        prog="train.py",
        description="Train an SB3 agent on the formation-flying env (rl-zoo style).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--algo", default="sac", choices=sorted(ALGOS), help="RL algorithm")
    p.add_argument("--env", default=DEFAULT_ENV, help="environment id")
    p.add_argument("-n", "--n-timesteps", type=int, default=-1,
                   help="total env steps (-1: the config's n_timesteps)")
    p.add_argument("--seed", type=int, default=-1, help="random seed (-1: drawn at random)")
    p.add_argument("-f", "--log-folder", default="logs", help="root of the run folders")
    p.add_argument("--eval-freq", type=int, default=50_000,
                   help="evaluate every this many env steps (-1: never)")
    p.add_argument("--eval-episodes", type=int, default=20, help="episodes per evaluation")
    p.add_argument("--stop-success", type=float, default=0.95,
                   help="stop once this success rate was reached in --stop-patience "
                        "consecutive evaluations (0: train for the full -n budget)")
    p.add_argument("--stop-patience", type=int, default=2,
                   help="consecutive evaluations at --stop-success that end the run")
    p.add_argument("--save-freq", type=int, default=50_000,
                   help="checkpoint every this many env steps (-1: never)")
    p.add_argument("--n-envs", type=int, default=-1, help="parallel envs (-1: the config's)")
    p.add_argument("--vec-env", choices=VEC_ENVS, default="auto",
                   help="VecEnv kind; auto: batched for Formation envs, else dummy")
    p.add_argument("--env-kwargs", nargs="*", default=None, metavar="KEY:VALUE",
                   help="env keyword arguments; values are YAML (task:{success_position: 0.5})")
    p.add_argument("-params", "--hyperparams", nargs="*", default=None, metavar="KEY:VALUE",
                   help="hyperparameter overrides; YAML values (policy_kwargs:{net_arch: [32]})")
    p.add_argument("-conf", "--conf-file", default=None,
                   help="hyperparameter YAML file (default: configs/<algo>.yml)")
    p.add_argument("--device", default="cpu", help="torch device")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (more than one was 10-50x slower on a shared 2-core box)")
    p.add_argument("--resume", default=None, metavar="RUN",
                   help="continue the run in folder RUN (its step count, buffer, statistics)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar with ETA (default: when stderr is a terminal)")
    p.add_argument("--max-minutes", type=float, default=None,
                   help="stop (and save) after this much wall time")
    p.add_argument("--summary-episodes", type=int, default=10,
                   help="episodes of the final evaluation (0: none)")
    p.add_argument("--verbose", type=int, default=1, help="0: quiet, 1: SB3's tables")
    return p


# --- run folders ------------------------------------------------------------------------------
def env_name(env_id: str) -> str:
    return env_id.split(":")[-1]


def next_run_dir(log_folder: str | Path, algo: str, env_id: str) -> Path:
    """``<log_folder>/<algo>/<env>_<N>`` with N one more than the largest present."""
    root = Path(log_folder) / algo
    name = env_name(env_id)
    ids = [0]
    if root.is_dir():
        for d in root.glob(f"{name}_*"):
            tail = d.name[len(name) + 1 :]
            if tail.isdigit():
                ids.append(int(tail))
    return root / f"{name}_{max(ids) + 1}"


def latest_model(run_dir: Path, env_id: str) -> tuple[Path, Path | None]:
    """The newest of the final model and the checkpoints, with its VecNormalize file."""
    candidates = []
    final = run_dir / f"{env_name(env_id)}.zip"
    if final.is_file():
        candidates.append((final.stat().st_mtime, final, run_dir / "vecnormalize.pkl"))
    for ckpt in run_dir.glob("rl_model_*_steps.zip"):
        steps = ckpt.stem.split("_")[-2]
        vn = run_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"
        candidates.append((ckpt.stat().st_mtime, ckpt, vn))
    if not candidates:
        raise FileNotFoundError(f"--resume: no model in {run_dir} (no final model, no checkpoint)")
    _, model, vecnorm = max(candidates, key=lambda c: c[0])
    return model, (vecnorm if vecnorm.is_file() else None)


def _dump_yaml(path: Path, data: dict) -> None:
    with open(path, "w") as f:
        yaml.safe_dump(data, f, sort_keys=False)


def _plain(value):
    """YAML-safe copy (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@contextmanager
def sigterm_as_interrupt():
    """Treat SIGTERM like Ctrl-C (save and exit) while training, and make SIGINT raise
    KeyboardInterrupt even where the launching shell ignored it (background jobs)."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
        previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not in the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)


# --- the run ----------------------------------------------------------------------------------
def prepare(args: argparse.Namespace) -> dict[str, Any]:
    """Resolve the arguments and hyperparameters of a new or resumed run (nothing is written)."""
    from agents import ALGOS

    if args.resume:
        run_dir = Path(args.resume)
        if not (run_dir / "args.yml").is_file():
            raise SystemExit(f"--resume {run_dir}: not a run folder (no args.yml)")
        with open(run_dir / "args.yml") as f:
            saved = yaml.safe_load(f)
        with open(run_dir / "config.yml") as f:
            hp = yaml.safe_load(f)
        for key in RESUME_KEEP:
            saved[key] = getattr(args, key)
        if args.n_timesteps > 0:
            saved["n_timesteps"] = args.n_timesteps
            hp["n_timesteps"] = args.n_timesteps
        run_args = argparse.Namespace(**{**vars(args), **saved})
        run_args.resume = str(run_dir)
        validate(hp, run_args.algo, ALGOS[run_args.algo], f"{run_dir}/config.yml")
        return {"args": run_args, "hp": hp, "run_dir": run_dir, "resume": True}

    hp = load_hyperparams(args.algo, args.env, path=args.conf_file)
    overrides = parse_key_values(args.hyperparams, "-params")
    if isinstance(overrides.get("env_kwargs"), dict) and isinstance(hp.get("env_kwargs"), dict):
        overrides["env_kwargs"] = merge_env_kwargs(hp["env_kwargs"], overrides["env_kwargs"])
    hp.update(overrides)
    if args.n_timesteps > 0:
        hp["n_timesteps"] = args.n_timesteps
    if args.n_envs > 0:
        hp["n_envs"] = args.n_envs
    source = args.conf_file or f"configs/{args.algo}.yml"
    validate(hp, args.algo, ALGOS[args.algo], f"{source} (with -params)")
    if args.seed < 0:
        args.seed = int(np.random.default_rng().integers(2**31 - 1))
    args.env_kwargs = merge_env_kwargs(hp.get("env_kwargs"),
                                       parse_key_values(args.env_kwargs, "--env-kwargs"))
    args.residual = check_residual(hp.get("residual"), f"{source} (with -params): residual")
    args.vec_env = resolve_vec_env(args.vec_env, args.env)
    args.n_timesteps = int(float(hp.get("n_timesteps", 100_000)))
    args.n_envs = int(hp.get("n_envs", 1))
    run_dir = next_run_dir(args.log_folder, args.algo, args.env)
    return {"args": args, "hp": hp, "run_dir": run_dir, "resume": False}


def _log_interval(algo: str, kwargs: dict, n_envs: int) -> int:
    from agents import OFF_POLICY

    if algo in OFF_POLICY:
        return max(4, n_envs)  # episodes; all envs end together on a time limit
    n_steps = kwargs.get("n_steps", 2048 if algo == "ppo" else 5)
    return max(1, round(20_000 / (n_steps * n_envs)))  # iterations: a table every ~20 k steps


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Run training from parsed CLI arguments; return the summary dict."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from agents import ALGOS, OFF_POLICY
    from agents.callbacks import EpisodeInfoCallback, SuccessEvalCallback, WallTimeLimit

    torch.set_num_threads(max(1, args.threads))
    try:
        plan = prepare(args)
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}") from err
    args, hp, run_dir, resume = plan["args"], plan["hp"], plan["run_dir"], plan["resume"]
    algo, env_id = args.algo, args.env
    run_dir.mkdir(parents=True, exist_ok=True)
    n_envs = int(hp.get("n_envs", 1))

    session = 0
    if resume:
        session = 1 + sum(1 for _ in run_dir.glob("resume*.monitor.csv"))
    monitor = run_dir / ("monitor.csv" if session == 0 else f"resume{session}.monitor.csv")

    normalize = hp.get("normalize", False)
    norm_kwargs = None
    if normalize:
        norm_kwargs = dict(normalize) if isinstance(normalize, dict) else {}
        if "gamma" in hp:
            norm_kwargs.setdefault("gamma", hp["gamma"])

    model_path = vecnorm_path = None
    if resume:
        model_path, vecnorm_path = latest_model(run_dir, env_id)
    seed = args.seed
    residual = getattr(args, "residual", None)
    venv = make_venv(env_id, n_envs, args.vec_env, seed + 7919 * session, args.env_kwargs,
                     monitor_file=monitor, normalize=norm_kwargs, normalize_path=vecnorm_path,
                     residual=residual)
    n_actions = int(np.prod(venv.action_space.shape))
    settings, kwargs = split(hp, n_actions)

    if resume:
        with quiet_load():
            model = ALGOS[algo].load(str(model_path), env=venv, device=args.device,
                                     tensorboard_log=str(run_dir / "tb"))
        buffer = run_dir / "replay_buffer.pkl"
        if algo in OFF_POLICY:
            if buffer.is_file() and model_path.name == f"{env_name(env_id)}.zip":
                model.load_replay_buffer(str(buffer))
            else:
                print(f"resume: no replay buffer matching {model_path.name}; starting it empty")
        print(f"resume: {model_path} at {model.num_timesteps} steps -> {args.n_timesteps}")
        # the new total becomes the run's target for a later --resume
        with open(run_dir / "args.yml") as f:
            saved = yaml.safe_load(f)
        saved["n_timesteps"] = hp["n_timesteps"] = int(args.n_timesteps)
        _dump_yaml(run_dir / "args.yml", saved)
        _dump_yaml(run_dir / "config.yml", _plain(hp))
    else:
        model = ALGOS[algo](settings["policy"], venv, seed=seed, device=args.device,
                            tensorboard_log=str(run_dir / "tb"), verbose=args.verbose, **kwargs)
        _dump_yaml(run_dir / "config.yml", _plain(hp))
        _dump_yaml(run_dir / "args.yml", _plain({**vars(args), "run_dir": str(run_dir)}))
    model.verbose = args.verbose

    callbacks = [EpisodeInfoCallback()]
    eval_cb = None
    if args.eval_freq > 0:
        n_eval = max(1, args.eval_episodes)
        eval_env = make_venv(env_id, n_eval, args.vec_env, seed + 10_000 + session, args.env_kwargs,
                             normalize=norm_kwargs, training=False, residual=residual)
        stop = getattr(args, "stop_success", 0.0) or 0.0
        eval_cb = SuccessEvalCallback(
            eval_env, n_eval_episodes=n_eval, eval_freq=max(args.eval_freq // n_envs, 1),
            best_model_save_path=str(run_dir), log_path=str(run_dir), deterministic=True,
            stop_success=stop if stop > 0 else None,
            patience=getattr(args, "stop_patience", 2), verbose=args.verbose, warn=False,
        )
        if resume:
            eval_cb.restore(run_dir / "evaluations.npz")
        callbacks.append(eval_cb)
    if args.save_freq > 0:
        callbacks.append(CheckpointCallback(
            max(args.save_freq // n_envs, 1), str(run_dir), name_prefix="rl_model",
            save_vecnormalize=True, verbose=0,
        ))
    budget = None
    if args.max_minutes:
        budget = WallTimeLimit(60.0 * args.max_minutes)
        callbacks.append(budget)

    progress = args.progress if args.progress is not None else sys.stderr.isatty()
    remaining = args.n_timesteps - model.num_timesteps
    start_steps = model.num_timesteps
    t0 = time.perf_counter()
    interrupted = False
    print(f"run folder: {run_dir}  ({algo} on {env_id}, {n_envs} x {args.vec_env} env, "
          f"seed {seed}, {remaining} steps to go)", flush=True)
    if remaining > 0:
        try:
            with sigterm_as_interrupt():
                model.learn(
                    total_timesteps=remaining, callback=CallbackList(callbacks),
                    progress_bar=progress, reset_num_timesteps=not resume,
                    tb_log_name=algo.upper(), log_interval=_log_interval(algo, kwargs, n_envs),
                )
        except KeyboardInterrupt:
            interrupted = True
            print(f"\ninterrupted at {model.num_timesteps} steps: saving", flush=True)
    wall = time.perf_counter() - t0
    _save(model, run_dir, env_id, algo in OFF_POLICY)
    steps_done = model.num_timesteps - start_steps
    summary: dict[str, Any] = {
        "run_dir": str(run_dir),
        "algo": algo,
        "env": env_id,
        "seed": seed,
        "timesteps": int(model.num_timesteps),
        "target_timesteps": int(args.n_timesteps),
        "session_steps": int(steps_done),
        "wall_time_s": round(wall, 1),
        "steps_per_s": round(steps_done / wall, 1) if wall > 0 else None,
        "interrupted": interrupted,
        "budget_reached": bool(budget and budget.reached),
        "stopped_by": _stop_reason(interrupted, budget, eval_cb, model, args),
    }
    if eval_cb is not None and eval_cb.best_timestep is not None:
        summary["best_eval_success"] = eval_cb.best_key[0]
        summary["best_eval_return"] = eval_cb.best_key[1]
        summary["best_eval_timestep"] = eval_cb.best_timestep
        if eval_cb.evaluations_successes:
            summary["last_eval_success"] = float(np.mean(eval_cb.evaluations_successes[-1]))
    if not interrupted and args.summary_episodes > 0:
        summary["final_evaluation"] = _final_evaluation(model, venv, args, norm_kwargs)
    _dump_yaml(run_dir / "summary.yml", _plain(_finite(summary)))
    try:
        venv.close()
        if eval_cb is not None:
            eval_cb.eval_env.close()
    except (BrokenPipeError, EOFError):
        pass
    print_summary(summary)
    return summary


def _stop_reason(interrupted, budget, eval_cb, model, args) -> str:
    """Which rule ended the session: the one-line answer of the end summary."""
    if interrupted:
        return "interrupted (Ctrl-C / SIGTERM)"
    if eval_cb is not None and eval_cb.stopped_by_success:
        return (f"solved: success >= {eval_cb.stop_success:.0%} in {eval_cb.patience} "
                f"consecutive evaluations of {eval_cb.n_eval_episodes} episodes")
    if budget is not None and budget.reached:
        return f"time budget (--max-minutes {args.max_minutes:g})"
    if model.num_timesteps >= args.n_timesteps:
        return f"step budget (-n {args.n_timesteps})"
    return "callback"


def _finite(d):
    if isinstance(d, dict):
        return {k: _finite(v) for k, v in d.items()}
    if isinstance(d, float) and not np.isfinite(d):
        return None
    return d


def _save(model, run_dir: Path, env_id: str, off_policy: bool) -> list[Path]:
    files = [run_dir / f"{env_name(env_id)}.zip"]
    model.save(str(files[0]))
    if off_policy:
        files.append(run_dir / "replay_buffer.pkl")
        model.save_replay_buffer(str(files[-1]))
    vecnorm = find_vecnormalize(model.get_env())
    if vecnorm is not None:
        files.append(run_dir / "vecnormalize.pkl")
        vecnorm.save(str(files[-1]))
    return files


def _final_evaluation(model, train_env, args, norm_kwargs) -> dict:
    from agents.evaluate import evaluate

    venv = make_venv(args.env, args.summary_episodes, args.vec_env, args.seed + 20_000,
                     args.env_kwargs, normalize=norm_kwargs, training=False,
                     residual=getattr(args, "residual", None))
    train_norm, eval_norm = find_vecnormalize(train_env), find_vecnormalize(venv)
    if train_norm is not None and eval_norm is not None:
        eval_norm.obs_rms = train_norm.obs_rms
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
                   if not p.name.startswith("rl_model_"))
    n_ckpt = len(list(run_dir.glob("rl_model_*_steps.zip")))
    lines += [
        f"  files in {run_dir}/: " + ", ".join(names) + f" and {n_ckpt} checkpoint(s)",
        f"  evaluate: python -m agents.evaluate {run_dir}",
        f"  resume:   python train.py --resume {run_dir} [-n TOTAL]",
        f"  curves:   tensorboard --logdir {run_dir / 'tb'}",
        "=" * 78,
    ]
    print("\n".join(lines), flush=True)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = build_parser().parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(max(1, args.threads)))
    return train(args)


if __name__ == "__main__":
    main()
