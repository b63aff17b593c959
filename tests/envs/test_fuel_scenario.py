"""The fuel scenario (issue 10 item 4): arrival time, time to go, the fuel, progress and hold
terms, their validation, the scenario file and its training recipe."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import formation_env  # noqa: F401
from formation_env import core
from formation_env.config import load_config, make_config

ENV = "Formation6DOF-v0"
TIME_ON = {"observation": {"time_to_go": True}}


def _rollout(env, seed, n, rng_seed=0, scale=0.3):
    """(observations, rewards, infos) of n random steps after reset(seed)."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(rng_seed)
    out = [(obs, 0.0, info)]
    for _ in range(n):
        a = np.clip(rng.normal(0.0, scale, 6), -1, 1)
        obs, r, terminated, truncated, info = env.step(a)
        out.append((obs, r, info))
        if terminated or truncated:
            break
    return out


# --- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    ({"reward": {"fuel_weight": -1.0}}, r"reward\.fuel_weight must be >= 0"),
    ({"reward": {"fuel_weight": "a lot"}}, r"reward\.fuel_weight must be a number"),
    ({"reward": {"progress_weight": -0.1}}, r"reward\.progress_weight must be >= 0"),
    ({"reward": {"hold_bonus": 2000.0}}, r"reward\.hold_bonus must be in \[0, 1000\], got 2000"),
    ({"task": {"arrival_time": -5.0}}, r"task\.arrival_time must be >= 0 s"),
    ({"task": {"arrival_time": 1800.0}},
     r"task\.arrival_time \+ task\.success_hold_time = 1800 \+ 300 s must not exceed the time "
     r"limit .* = 2000 s \(in \[0, 1700\] s\)"),
    ({"task": {"arrival_time": 50.0, "max_episode_steps": 100}, "dt": 0.5},
     r"task\.arrival_time .* must not exceed the time limit"),
    ({"observation": {"time_to_go": "yes"}}, r"observation\.time_to_go must be true or false"),
])
def test_bad_values_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV, **kwargs)


def test_arrival_check_in_a_scenario_mapping_and_at_the_limit():
    with pytest.raises(ValueError, match=r"task\.arrival_time \+ task\.success_hold_time"):
        load_config({"task": {"arrival_time": 1701.0}})
    assert load_config({"task": {"arrival_time": 1700.0}}).task.arrival_time == 1700.0


# --- the scenario ---------------------------------------------------------------------------
def test_scenario_loads_and_passes_the_checker():
    cfg = make_config("fuel")
    assert cfg.name == "fuel" and cfg.task.arrival_time == 1700.0
    limit = cfg.task.max_episode_steps * cfg.scenario.dt
    assert cfg.task.arrival_time == limit - cfg.task.success_hold_time  # the success window
    assert cfg.reward.fuel_weight > 0 and cfg.observation.time_to_go
    env = gym.make(ENV, scenario="fuel")
    assert env.observation_space.shape == (core.OBS_BASE + core.OBS_GUIDANCE + core.OBS_TIME,)
    check_env(env.unwrapped, skip_render_check=True)
    # the physics and the success test are the default task's: same trajectory, same delta-v
    plain = gym.make(ENV)
    a, b = _rollout(env, 5, 60), _rollout(plain, 5, 60)
    for (_, _, ia), (_, _, ib) in zip(a, b, strict=True):
        assert np.array_equal(ia["state"], ib["state"]) and ia["delta_v"] == ib["delta_v"]


def test_default_env_has_no_time_features_and_reward_is_unchanged():
    cfg = make_config()
    assert (cfg.task.arrival_time, cfg.reward.fuel_weight, cfg.reward.progress_weight,
            cfg.reward.hold_bonus, cfg.observation.time_to_go) == (0.0, 0.0, 0.0, 0.0, False)
    assert gym.make(ENV).observation_space.shape == (core.OBS_BASE,)


# --- time to go -------------------------------------------------------------------------------
@pytest.mark.parametrize("extra", [{}, {"task": {"randomize_target": True}},
                                   {"observation": {"guidance_features": True}},
                                   {"task": {"randomize_target": True},
                                    "observation": {"guidance_features": True}}])
def test_time_to_go_is_exact_and_the_rest_unchanged(extra):
    task = {"max_episode_steps": 80, "success_hold_time": 20.0, "arrival_time": 30.0,
            **extra.get("task", {})}
    obs_cfg = extra.get("observation", {})
    plain = gym.make(ENV, task=task, observation=obs_cfg)
    timed = gym.make(ENV, task=task, observation={**obs_cfg, "time_to_go": True})
    n0 = plain.observation_space.shape[0]
    assert timed.observation_space.shape == (n0 + 2,)
    a, b = _rollout(timed, 9, 200), _rollout(plain, 9, 200)
    assert len(a) == 81  # truncated at the time limit
    for k, ((oa, ra, _), (ob, rb, _)) in enumerate(zip(a, b, strict=True)):
        assert np.array_equal(oa[:n0], ob) and ra == rb
        expected = np.array([(80 - k) / 80, (30 - k) / 80], dtype=np.float32)
        assert np.array_equal(oa[n0:], expected), (k, oa[n0:], expected)
        assert timed.observation_space.contains(oa)
    blocks = core.observation_blocks(timed.unwrapped.adapter_spec.core_params)
    assert blocks[-1][0].name == "time_to_go" and blocks[-1][1] == n0


def test_time_to_go_restarts_with_each_episode_in_the_batched_adapters():
    from formation_env.envs.sb3 import FormationSB3VecEnv

    n = 7
    venv = FormationSB3VecEnv(2, seed=3, task={"max_episode_steps": n, "success_hold_time": 2.0},
                              observation={"time_to_go": True})
    obs = venv.reset()
    assert np.array_equal(obs[:, -2], [1.0, 1.0])
    for k in range(1, 3 * n + 1):
        obs, _, dones, infos = venv.step(np.zeros((2, 6)))
        left = np.float32((n - k % n) / n)
        if k % n == 0:  # ended and reset: the new episode's first observation
            assert dones.all() and np.array_equal(obs[:, -2], [1.0, 1.0])
            assert all(info["terminal_observation"][-2] == 0.0 for info in infos)
        else:
            assert not dones.any() and np.array_equal(obs[:, -2], [left, left]), k
    single = gym.make(ENV, task={"max_episode_steps": n, "success_hold_time": 2.0},
                      observation={"time_to_go": True})
    venv = gym.make_vec(ENV, num_envs=2, vectorization_mode="vector_entry_point",
                        task={"max_episode_steps": n, "success_hold_time": 2.0},
                        observation={"time_to_go": True})
    vo, _ = venv.reset(seed=4)
    so, _ = single.reset(seed=5)
    assert np.array_equal(vo[1], so)
    for _ in range(4):
        vo, *_ = venv.step(np.full((2, 6), 0.1))
        so, *_ = single.step(np.full(6, 0.1))
        assert np.array_equal(vo[1], so)


# --- reward terms -------------------------------------------------------------------------------
def test_fuel_term_is_minus_weight_times_the_delta_v_increment():
    w = 37.0
    priced = gym.make(ENV, reward={"fuel_weight": w})
    plain = gym.make(ENV)
    a, b = _rollout(priced, 2, 300, scale=0.6), _rollout(plain, 2, 300, scale=0.6)
    dv = np.array([info["delta_v"] for _, _, info in a])
    ctrl = np.array([ia["reward_ctrl"] - ib["reward_ctrl"] for (_, _, ia), (_, _, ib)
                     in zip(a, b, strict=True)])
    rew = np.array([ra - rb for (_, ra, _), (_, rb, _) in zip(a, b, strict=True)])
    np.testing.assert_allclose(ctrl[1:], -w * np.diff(dv), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rew[1:], -w * np.diff(dv), rtol=1e-9, atol=1e-12)
    # a real spend (measured 1.37 m/s over the 300 random steps); none on reset
    assert dv[-1] > 0.3 and ctrl[0] == 0.0


def test_progress_term_pays_the_distance_closed_and_telescopes():
    env = gym.make(ENV, reward={"progress_weight": 2.5, "position_weight": 0.0})
    out = _rollout(env, 4, 300, scale=0.8)
    d = np.array([info["position_error"] for _, _, info in out])
    pos = np.array([info["reward_position"] for _, _, info in out])
    np.testing.assert_allclose(pos[1:], 2.5 * (d[:-1] - d[1:]), rtol=1e-9, atol=1e-12)
    assert pos[0] == 0.0
    assert pos.sum() == pytest.approx(2.5 * (d[0] - d[-1]), rel=1e-9)
    assert np.abs(d[-1] - d[0]) > 1.0  # it moved


def test_position_terms_and_hold_bonus_count_from_the_arrival_time():
    b, arrival = 0.75, 40
    wide = {"success_position": 1e5, "success_velocity": 100.0, "success_attitude_deg": 180.0,
            "success_rate_deg": 1e4}  # inside every tolerance all the time
    env = gym.make(ENV, task={"arrival_time": float(arrival), **wide},
                   reward={"hold_bonus": b})
    rw = env.unwrapped.config.reward
    out = _rollout(env, 1, 80)
    for k, (_, _, info) in enumerate(out):
        d = info["position_error"]
        kernels = (rw.position_kernel_weights[0] * math.exp(-d / rw.position_kernel_scales[0])
                   + rw.position_kernel_weights[1] * math.exp(-d / rw.position_kernel_scales[1]))
        if k < arrival:
            assert info["reward_position"] == 0.0 and info["reward_position_fine"] == 0.0, k
        else:
            assert info["reward_position"] == pytest.approx(-rw.position_weight * d / 100.0)
            assert info["reward_position_fine"] == pytest.approx(kernels + b, rel=1e-12), k
    # the largest per-step reward (the terminal term's r_max) includes the bonus
    assert rw.max_reward == pytest.approx(2.0 + b)


def test_hold_bonus_only_inside_the_tolerances():
    env = gym.make(ENV, reward={"hold_bonus": 5.0})  # the default start is far outside
    out = _rollout(env, 1, 30)
    assert max(info["reward_position_fine"] for _, _, info in out) < 1e-3
