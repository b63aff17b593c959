"""The model-based baselines: success on the default task, batching, the predict contract."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import formation_env  # noqa: F401  (registers the env)
from agents import CONTROLLERS
from agents.controllers import PDPlusController, PlantSource, sat_norm, sat_norm_rate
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
    # measured 1.30 m/s (pd and smc, seed 0), 3x the episode's fuel floor (0.44 m/s,
    # agents.optimal.episode_floor; not computed here, it needs the opt extra): 4 m/s, 9 floors,
    # still fails a controller that fights the dynamics (chatter, overshoot, oscillation)
    assert info["delta_v"] < 4.0


def test_pd_error_shrinks_fast():
    """The guidance caps the approach speed at v_max (0.3 m/s): at most ~v_max * 300 s = 90 m
    closes in 300 s (measured 84 m of the 137 m start error); at least 30 % of that must."""
    info, errors = _episode(PDPlusController, seed=3, steps=300)
    v_max = PDPlusController(gym.make("Formation6DOF-v0")).v_max
    assert errors[0] - errors[-1] > 0.3 * v_max * 300.0, (errors[0], errors[-1])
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
    plant = envs.unwrapped.plant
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


def test_one_plant_interface_on_every_adapter():
    """The single env, the Gymnasium vector env, the SB3 VecEnv (wrapped too) and a DummyVecEnv
    of single envs give the same plant for the same seeds, and PD+ the same action."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    n, seed = 2, 21
    singles = [gym.make("Formation6DOF-v0") for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    vec = gym.make_vec("Formation6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point")
    vec.reset(seed=seed)
    sb3 = VecNormalize(FormationSB3VecEnv(n, seed=seed))
    sb3.reset()
    dummy = DummyVecEnv([lambda: gym.make("Formation6DOF-v0")] * n)
    dummy.seed(seed)
    dummy.reset()
    plants = [PlantSource(e)() for e in (vec, sb3, dummy)]
    one = [PlantSource(e)() for e in singles]
    assert one[0].num_envs == 1 and one[0].state.shape == (1, 26)
    for p in plants:
        assert p.num_envs == n and p.packed_model.shape == (n, one[0].packed_model.shape[1])
        np.testing.assert_array_equal(p.state, np.concatenate([q.state for q in one]))
        np.testing.assert_array_equal(p.target_q, np.concatenate([q.target_q for q in one]))
        np.testing.assert_array_equal(p.action_scale, [0.5] * 3 + [1e-4] * 3)
        assert p.max_episode_steps == 2000 and p.dt == 1.0 and p.config == one[0].config
    actions = [PDPlusController(e).predict(np.zeros((n, 27)))[0] for e in (vec, sb3, dummy)]
    single = np.stack([PDPlusController(e).predict(np.zeros(27))[0] for e in singles])
    for a in actions:
        np.testing.assert_array_equal(a, single)


def test_plant_source_refuses_other_envs():
    with pytest.raises(TypeError, match="not a Formation env"):
        PlantSource(gym.make("Pendulum-v1"))
    from stable_baselines3.common.vec_env import DummyVecEnv

    with pytest.raises(TypeError, match="not Formation envs"):
        PlantSource(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
