"""Training callbacks: TensorBoard episode statistics, the wall-time budget, and the evaluation that
picks the best model by success and stops a solved run."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from agents.envs import EPISODE_INFO_KEYS, find_vecnormalize


class EpisodeInfoCallback(BaseCallback):
    """Log each finished training episode's reward terms and outcome to TensorBoard.

    ``episode/<reward_term>``: the term summed over the episode (every ``reward_*`` info key);
    ``episode/<key>``: the final value of :data:`~agents.envs.EPISODE_INFO_KEYS` (success,
    final errors, delta-v), averaged over the episodes between two log dumps. SB3 itself logs
    ``rollout/success_rate`` and ``eval/success_rate`` from ``info["is_success"]``.
    """

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        self._sums: list[dict[str, float]] = []

    def _on_training_start(self) -> None:
        self._sums = [{} for _ in range(self.training_env.num_envs)]

    def _on_step(self) -> bool:
        infos, dones = self.locals.get("infos", ()), self.locals.get("dones", ())
        for i, info in enumerate(infos):
            sums = self._sums[i]
            for key, value in info.items():
                if key.startswith("reward_") and np.ndim(value) == 0:
                    sums[key] = sums.get(key, 0.0) + float(value)
            if i < len(dones) and dones[i]:
                for key, total in sums.items():
                    self.logger.record_mean(f"episode/{key}", total)
                for key in EPISODE_INFO_KEYS:
                    value = info.get(key)
                    if value is not None and np.ndim(value) == 0:
                        self.logger.record_mean(f"episode/{key}", float(value))
                self._sums[i] = {}
        return True


class WallTimeLimit(BaseCallback):
    """Stop training cleanly once ``max_seconds`` of wall time have passed."""

    def __init__(self, max_seconds: float, verbose: int = 0):
        super().__init__(verbose)
        self.max_seconds = float(max_seconds)
        self.reached = False

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._start > self.max_seconds:
            self.reached = True
            return False
        return True


class SuccessEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that ranks models by evaluated success first, then return, and
    stops training once the agent is solved.

    After every evaluation the model is saved as ``best_model.zip`` (with its VecNormalize
    statistics in ``best_model_vecnormalize.pkl``) when ``(success rate, mean return)`` beats
    the best so far, compared in that order: a model that succeeds more often wins whatever its
    return. SB3's own rule (return only) can keep a model that fails where a later one succeeds.

    Stopping rule: training ends when ``patience`` consecutive evaluations each reached a success
    rate of at least ``stop_success`` (``None`` disables it). ``stopped_by_success`` says whether
    it fired. The rule reads the env's ``info["is_success"]``; an env without it never stops.

    Args:
        eval_env: the evaluation VecEnv (one episode per env and evaluation).
        best_model_save_path: folder for ``best_model.zip`` (``None``: no saving).
        stop_success: success rate in (0, 1] that counts as solved, or ``None``.
        patience: consecutive solved evaluations needed to stop, >= 1.
        save_fn: ``save_fn(model, path)`` writes a model (default ``model.save``); the trainer
            passes its crash-safe writer.
        **kwargs: passed to ``EvalCallback`` (``n_eval_episodes``, ``eval_freq``, ...).
    """

    def __init__(self, eval_env, *, best_model_save_path: str | None = None,
                 stop_success: float | None = 0.95, patience: int = 2, save_fn=None, **kwargs):
        if stop_success is not None and not 0.0 < stop_success <= 1.0:
            raise ValueError(f"stop_success must be in (0, 1] or None, got {stop_success!r}")
        if patience < 1:
            raise ValueError(f"patience must be >= 1, got {patience!r}")
        kwargs.pop("callback_on_new_best", None)
        super().__init__(eval_env, best_model_save_path=None, **kwargs)
        self.save_dir = None if best_model_save_path is None else Path(best_model_save_path)
        self.stop_success = stop_success
        self.patience = int(patience)
        self.save_fn = save_fn
        self.best_key: tuple[float, float] = (-np.inf, -np.inf)
        self.best_timestep: int | None = None
        self.solved_streak = 0
        self.stopped_by_success = False
        self.evaluations_wall_time: list[float] = []
        self._wall_offset = 0.0

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._t0 = time.perf_counter()

    def _on_step(self) -> bool:
        n_before = len(self.evaluations_timesteps)
        continue_training = super()._on_step()
        if len(self.evaluations_timesteps) == n_before:
            return continue_training
        self.evaluations_wall_time.append(
            self._wall_offset + time.perf_counter() - getattr(self, "_t0", time.perf_counter()))
        if self.log_path is not None:
            self._write_log()
        success = (float(np.mean(self.evaluations_successes[-1]))
                   if len(self.evaluations_successes) == len(self.evaluations_timesteps)
                   else float("nan"))
        key = (0.0 if np.isnan(success) else success, float(np.mean(self.evaluations_results[-1])))
        if key > self.best_key:
            self.best_key = key
            self.best_timestep = int(self.num_timesteps)
            if self.verbose >= 1:
                print(f"New best model: success {key[0]:.0%}, return {key[1]:.1f}")
            if self.save_dir is not None:
                self._save_best()
        solved = self.stop_success is not None and success >= self.stop_success
        self.solved_streak = self.solved_streak + 1 if solved else 0
        if self.solved_streak >= self.patience:
            self.stopped_by_success = True
            if self.verbose >= 1:
                print(f"Solved: success >= {self.stop_success:.0%} in {self.patience} "
                      "consecutive evaluations; stopping")
            return False
        return continue_training

    def _write_log(self) -> None:
        """``evaluations.npz`` as SB3 writes it, plus ``wall_time`` [s] of each evaluation
        since the run started (resumed sessions continue the clock)."""
        extra = {}
        if len(self.evaluations_successes) == len(self.evaluations_timesteps):
            extra["successes"] = self.evaluations_successes
        np.savez(self.log_path, timesteps=self.evaluations_timesteps,
                 results=self.evaluations_results, ep_lengths=self.evaluations_length,
                 wall_time=self.evaluations_wall_time, **extra)

    def _save_best(self) -> None:
        path = self.save_dir / "best_model.zip"
        if self.save_fn is None:
            self.model.save(str(path))
        else:
            self.save_fn(self.model, path)
        vecnorm = find_vecnormalize(self.model.get_env())
        if vecnorm is not None:
            vecnorm.save(str(self.save_dir / "best_model_vecnormalize.pkl"))

    def restore(self, npz_path: Path | str) -> None:
        """Continue the history of ``evaluations.npz`` after a resume: the best key and the
        solved streak are recomputed from it."""
        restore_eval_history(self, npz_path)
        path = Path(npz_path)
        if path.is_file():
            with np.load(path) as data:
                if "wall_time" in data.files:
                    self.evaluations_wall_time = [float(t) for t in data["wall_time"]]
        if len(self.evaluations_wall_time) != len(self.evaluations_timesteps):
            self.evaluations_wall_time = [float("nan")] * len(self.evaluations_timesteps)
        finite = [t for t in self.evaluations_wall_time if np.isfinite(t)]
        self._wall_offset = max(finite) if finite else 0.0
        self.best_key, self.best_timestep, self.solved_streak = (-np.inf, -np.inf), None, 0
        for k, (t, results) in enumerate(zip(self.evaluations_timesteps,
                                             self.evaluations_results)):
            success = (float(np.mean(self.evaluations_successes[k]))
                       if k < len(self.evaluations_successes) else float("nan"))
            key = (0.0 if np.isnan(success) else success, float(np.mean(results)))
            if key > self.best_key:
                self.best_key, self.best_timestep = key, int(t)
            solved = self.stop_success is not None and success >= self.stop_success
            self.solved_streak = self.solved_streak + 1 if solved else 0


def restore_eval_history(callback: EvalCallback, npz_path: Path | str) -> None:
    """Continue an ``EvalCallback``'s ``evaluations.npz`` and best score after a resume."""
    path = Path(npz_path)
    if not path.is_file():
        return
    data = np.load(path)
    callback.evaluations_timesteps = list(data["timesteps"])
    callback.evaluations_results = [list(r) for r in data["results"]]
    callback.evaluations_length = [list(r) for r in data["ep_lengths"]]
    if "successes" in data.files:
        callback.evaluations_successes = [list(r) for r in data["successes"]]
    if len(callback.evaluations_results):
        callback.best_mean_reward = float(np.max([np.mean(r) for r in data["results"]]))
