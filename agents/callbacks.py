"""Training callbacks: TensorBoard episode statistics, wall-time budget, VecNormalize saving."""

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


class SaveVecNormalize(BaseCallback):
    """Save the VecNormalize statistics (for ``EvalCallback``'s ``callback_on_new_best``)."""

    def __init__(self, path: Path | str, verbose: int = 0):
        super().__init__(verbose)
        self.path = Path(path)

    def _on_step(self) -> bool:
        vecnorm = find_vecnormalize(self.model.get_env())
        if vecnorm is not None:
            vecnorm.save(str(self.path))
        return True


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
