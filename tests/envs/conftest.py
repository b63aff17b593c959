"""Shared helpers for the environment tests."""

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import gymnasium as gym

import formation_env  # noqa: F401  (registers Formation6DOF-v0)
from formation_env.config import available_scenarios

SCENARIOS = available_scenarios()

# A short-episode configuration where some envs tumble (full z torque: J_z = 0.003 kg m^2
# reaches the 1 rad/s limit in about 30 s) and the others are truncated.
TUMBLE_AFTER = 30


def mixed_actions(rng, n_envs, n_steps, tumble=(1,)):
    """Actions (n_steps, n_envs, 6) float32: random small ones, full z torque for ``tumble``."""
    a = rng.uniform(-0.3, 0.3, size=(n_steps, n_envs, 6)).astype(np.float32)
    for i in tumble:
        if i < n_envs:
            a[:, i, :] = 0.0
            a[:, i, 5] = 1.0
    return a


@pytest.fixture
def make():
    envs = []

    def _make(**kwargs):
        env = gym.make("Formation6DOF-v0", **kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()
