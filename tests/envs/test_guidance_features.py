"""observation.guidance_features: the guidance errors v - v_c and w_r - w_c in the observation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import formation_env  # noqa: F401
from formation_env import core
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_conj, quat_mul, quat_to_rotvec

ON = {"observation": {"guidance_features": True}}


def _sat_command(gain, limit, err):
    """-sat(gain err, limit), sat limiting the norm (computed here independently of the core)."""
    cmd = gain * err
    n = np.linalg.norm(cmd)
    return -(cmd if n <= limit else cmd * (limit / n))


def _expected(env):
    """The 12 guidance features from the env's state, target and config."""
    u = env.unwrapped
    x, cfg = u.state, u.config
    rw, ob = cfg.reward, cfg.observation
    e_p = x[L.P] - u.target_p
    q_e = quat_mul(quat_conj(u.target_q), x[L.Q_R])
    phi = quat_to_rotvec(q_e if q_e[0] >= 0 else -q_e)
    gv = x[L.V] - _sat_command(rw.guidance_position_gain, rw.guidance_max_speed, e_p)
    gw = x[L.W_R] - _sat_command(rw.guidance_attitude_gain, rw.guidance_max_rate, phi)
    return np.concatenate([np.clip(gv / ob.velocity_scale, -ob.clip, ob.clip),
                           np.clip(gw / ob.rate_scale, -ob.clip, ob.clip),
                           np.tanh(gv / ob.fine_velocity), np.tanh(gw / ob.fine_rate)])


@pytest.mark.parametrize("randomize", [False, True])
def test_features_are_the_guidance_errors_and_the_rest_is_unchanged(randomize):
    task = {"task": {"randomize_target": randomize}}
    plain = gym.make("Formation6DOF-v0", **task)
    guided = gym.make("Formation6DOF-v0", **task, **ON)
    n0 = plain.observation_space.shape[0]
    assert guided.observation_space.shape == (n0 + core.OBS_GUIDANCE,)
    o0, _ = plain.reset(seed=3)
    o1, _ = guided.reset(seed=3)
    rng = np.random.default_rng(0)
    for step in range(400):
        assert np.array_equal(o1[:n0], o0), step
        np.testing.assert_allclose(o1[n0:], _expected(guided), rtol=2e-6, atol=2e-6)
        assert guided.observation_space.contains(o1)
        a = np.clip(rng.normal(0.0, 0.6, 6), -1, 1).astype(np.float32)
        o0, r0, *_ = plain.step(a)
        o1, r1, *_ = guided.step(a)
        assert r1 == r0
    assert np.abs(o1[n0:n0 + 3]).max() > 0.05, "the velocity error stayed near zero: weak test"


def test_bounds_checker_and_vector_env():
    env = gym.make("Formation6DOF-v0", **ON)
    check_env(env.unwrapped, skip_render_check=True)
    low, high = env.observation_space.low, env.observation_space.high
    clip = env.unwrapped.config.observation.clip
    np.testing.assert_array_equal(high[27:33], clip)  # the coarse errors are clipped
    np.testing.assert_array_equal(high[33:], 1.0)  # the fine ones are tanh
    np.testing.assert_array_equal(low, -high)
    venv = gym.make_vec("Formation6DOF-v0", num_envs=3, vectorization_mode="vector_entry_point",
                        **ON)
    obs, _ = venv.reset(seed=11)
    for i in range(3):
        single, _ = env.reset(seed=11 + i)
        assert np.array_equal(obs[i], single)


def test_flag_is_validated():
    with pytest.raises(ValueError, match=r"observation\.guidance_features"):
        gym.make("Formation6DOF-v0", observation={"guidance_features": "yes"})
