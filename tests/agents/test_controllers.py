"""The model-based baselines: success on the default task, batching, the predict contract."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import formation_env  # noqa: F401  (registers the env)
from agents import CONTROLLERS
from agents.controllers import PDPlusController, read_plant, sat_norm, sat_norm_rate
from formation_env.envs.sb3 import FormationSB3VecEnv


def _episode(ctrl_cls, seed=0, steps=None, **kwargs):
    env = gym.make("Formation6DOF-v0")
    ctrl = ctrl_cls(env, **kwargs)
    obs, info = env.reset(seed=seed)
    errors = [info["position_error"]]
    for _ in range(steps or 10**9):
        action, _ = ctrl.predict(obs)
        assert action.shape == (6,) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
        obs, _, terminated, truncated, info = env.step(action)
        errors.append(info["position_error"])
        if terminated or truncated:
            break
    return info, np.array(errors)


@pytest.mark.parametrize("name", ["pd", "smc"])  # mpc: tests/agents/test_optimal.py
def test_controller_succeeds_on_default_task(name):
    info, _ = _episode(CONTROLLERS[name], seed=0)
    assert info["is_success"], info
    assert info["termination"] == ""
    assert info["position_error"] < 0.01 and info["attitude_error"] < 0.01
    assert info["delta_v"] < 2.0


def test_pd_error_shrinks_fast():
    info, errors = _episode(PDPlusController, seed=3, steps=300)
    assert errors[-1] < 0.5 * errors[0]
    assert info["attitude_error"] < 30.0


def test_controller_inverts_the_action_map():
    """Under the cubic action map the PD+ action, mapped by the env, is the linear env's one."""
    envs = {k: gym.make("Formation6DOF-v0", actuators={"action_exponent": k}) for k in (1.0, 3.0)}
    acts = {}
    for k, env in envs.items():
        obs, _ = env.reset(seed=5)
        for _ in range(20):
            action, _ = PDPlusController(env).predict(obs)
            obs, *_ = env.step(action)
        acts[k] = action.astype(np.float64)
    np.testing.assert_allclose(np.sign(acts[3.0]) * np.abs(acts[3.0]) ** 3, acts[1.0],
                               rtol=1e-4, atol=1e-6)
    assert envs[3.0].unwrapped.state.tolist() == pytest.approx(envs[1.0].unwrapped.state.tolist())


def test_batched_equals_single():
    n, seed = 3, 11
    venv = FormationSB3VecEnv(n, seed=seed)
    obs = venv.reset()
    batched, _ = PDPlusController(venv).predict(obs)
    assert batched.shape == (n, 6)
    for i in range(n):
        env = gym.make("Formation6DOF-v0")
        o, _ = env.reset(seed=seed + i)
        single, _ = PDPlusController(env).predict(o)
        np.testing.assert_allclose(single, batched[i], rtol=1e-6, atol=1e-7)


def test_gymnasium_vector_env():
    envs = gym.make_vec("Formation6DOF-v0", num_envs=2, vectorization_mode="vector_entry_point")
    obs, _ = envs.reset(seed=0)
    plant = read_plant(envs)
    assert plant.state.shape == (2, 26) and plant.target_q.shape == (2, 4)
    action, state = PDPlusController(envs).predict(obs, state=None, episode_start=None)
    assert action.shape == (2, 6) and state is None


def test_saturation_helpers():
    z = np.array([[3.0, 4.0, 0.0], [0.1, 0.0, 0.0]])
    np.testing.assert_allclose(sat_norm(z, 1.0), [[0.6, 0.8, 0.0], [0.1, 0.0, 0.0]])
    # the rate of the saturated map, against a finite difference
    zd = np.array([[0.3, -0.2, 0.5], [1.0, 2.0, 3.0]])
    h = 1e-7
    fd = (sat_norm(z + h * zd, 1.0) - sat_norm(z - h * zd, 1.0)) / (2 * h)
    np.testing.assert_allclose(sat_norm_rate(z, zd, 1.0), fd, atol=1e-6)
