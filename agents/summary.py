"""The end of a training session: why it stopped, the fields of ``summary.yml``, the final
evaluation and the printed summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agents.lazy_envs import find_vecnormalize, make_venv
from agents.run_folder import tensorboard_dir
from agents.train_args import command_name, evaluate_command


def run_summary(args, run_dir: Path, model, start_steps: int, wall: float, interrupted: bool,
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


def stop_reason(signame, budget, eval_cb, model, args, callbacks=()) -> str:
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


def finite(d):
    if isinstance(d, dict):
        return {k: finite(v) for k, v in d.items()}
    if isinstance(d, float) and not np.isfinite(d):
        return None
    return d


def final_evaluation(model, train_env, args, norm_kwargs) -> dict:
    from agents.rollout import evaluate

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
    from agents.rollout import format_summary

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
        f"  evaluate: {evaluate_command()} {run_dir}",
        f"  resume:   {command_name()} --resume {run_dir} [-n TOTAL]",
    ]
    if s.get("tensorboard_dir"):
        lines.append(f"  curves:   tensorboard --logdir {s['tensorboard_dir']}")
    lines += [
        "=" * 78,
    ]
    print("\n".join(lines), flush=True)
