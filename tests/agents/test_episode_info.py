"""EpisodeInfoCallback: per-episode sums of the reward terms and the final outcome keys."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from agents.callbacks import EpisodeInfoCallback


class _Logger:
    def __init__(self):
        self.records: dict[str, list[float]] = {}

    def record_mean(self, key, value):
        self.records.setdefault(key, []).append(value)


def test_sums_each_envs_reward_terms_over_its_episode_and_logs_the_final_outcome():
    rng = np.random.default_rng(0)
    n_envs, n_steps = 3, 40
    cb = EpisodeInfoCallback()
    logger = _Logger()
    cb.model = SimpleNamespace(logger=logger)  # BaseCallback.logger is model.logger
    cb._on_training_start()
    running = [dict(a=0.0, b=0.0) for _ in range(n_envs)]
    expected: dict[str, list[float]] = {}
    for _ in range(n_steps):
        dones = rng.random(n_envs) < 0.15
        infos = []
        for i in range(n_envs):
            a, b = rng.normal(), rng.normal()
            info = {"reward_a": a, "reward_b": b, "reward_vector": np.ones(3),
                    "position_error": float(i), "other": "x"}
            running[i]["a"] += a
            running[i]["b"] += b
            if dones[i]:
                info["is_success"] = bool(i % 2)
                expected.setdefault("episode/reward_a", []).append(running[i]["a"])
                expected.setdefault("episode/reward_b", []).append(running[i]["b"])
                expected.setdefault("episode/is_success", []).append(float(i % 2))
                expected.setdefault("episode/position_error", []).append(float(i))
                running[i] = dict(a=0.0, b=0.0)
            infos.append(info)
        cb.locals = {"infos": infos, "dones": dones}
        assert cb._on_step() is True
    assert expected, "the random episode ends produced no finished episode"
    assert sorted(logger.records) == sorted(expected)
    for key, values in expected.items():
        np.testing.assert_allclose(sorted(logger.records[key]), sorted(values), rtol=1e-12)
