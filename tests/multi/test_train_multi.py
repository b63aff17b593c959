"""FormationMulti6DOF-v0 through train.py's env factory (one SB3 row per follower)."""

from __future__ import annotations

import numpy as np

from agents.envs import make_raw_venv
from formation_env import core


def test_the_env_factory_builds_one_row_per_follower_and_keeps_the_step_clock():
    venv = make_raw_venv("FormationMulti6DOF-v0", 2, "auto", 0,
                         {"formation": "triangle", "observation": {"time_to_go": True}})
    try:
        assert venv.num_envs == 2 * 3
        obs = venv.reset()
        blocks = {b.name: start for b, start in core.observation_blocks(
            core.make_params(venv.plant.config))}
        j = blocks["time_to_go"]
        limit = venv.plant.config.task.max_episode_steps
        np.testing.assert_allclose(obs[:, j], 1.0, rtol=1e-6)
        for k in range(1, 6):
            obs, *_ = venv.step(np.zeros((venv.num_envs, 6), dtype=np.float32))
            # (T - t) / T after k steps: the multi batch carries the core's step counter
            np.testing.assert_allclose(obs[:, j], (limit - k) / limit, rtol=1e-6)
    finally:
        venv.close()
