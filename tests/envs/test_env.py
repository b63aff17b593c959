"""The single env: API checks, determinism, pickling, bad input, reward, episode end."""

import math
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from formation_env import core
from formation_env.dynamics import layout as L
from formation_env.simulation import seed_scenario, simulate

from .conftest import SCENARIOS, TUMBLE_AFTER

TERM_KEYS = ["reward_" + t for t in core.TERM_NAMES]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_check_env_gymnasium_and_sb3_without_warnings(scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("Formation6DOF-v0", scenario=scenario)
        # check_env itself warns on a wrapped env and asks for the unwrapped one
        check_env(env.unwrapped, skip_render_check=scenario != "default")
        sb3_check_env(gym.make("Formation6DOF-v0", scenario=scenario))


def test_check_env_randomised_target_and_body_force():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("Formation6DOF-v0", task={"randomize_target": True},
                       actuators={"force_frame": "body"}, leader_attitude="rigid")
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env)
    assert env.observation_space.shape == (34,)


def test_registration_string_entry_point_in_a_fresh_interpreter():
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('formation_env:Formation6DOF-v0')\n"
        "assert env.spec.max_episode_steps == 2000\n"
        "assert 'Formation6DOF-v0' in gym.registry\n"
        "print(env.spec.entry_point, env.spec.vector_entry_point)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert "formation_env.envs.formation:Formation6DOFEnv" in out.stdout
    assert "formation_env.envs.vector:Formation6DOFVectorEnv" in out.stdout


def test_spaces_and_public_attributes(make):
    env = make()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
    assert env.observation_space.dtype == np.float32 and env.observation_space.shape == (27,)
    u = env.unwrapped
    _, info = env.reset(seed=1)
    assert u.state.shape == (26,) and np.array_equal(u.state, info["state"])
    assert np.array_equal(u.target_p, [100.0, 70.0, 50.0])
    assert np.array_equal(u.target_q, [0.0, 1.0, 0.0, 0.0])
    assert np.array_equal(u.action_scale, [0.5, 0.5, 0.5, 1e-4, 1e-4, 1e-4])
    assert u.dt == 1.0 and u.params.shape == (L.PARAM_SIZE,)
    assert np.array_equal(u.params, u.model_params.pack())
    assert u.model_params.leader_mode == "free" and u.model_params.leader_attitude == "lvlh"


def test_info_keys_from_reset_and_step(make):
    env = make()
    _, info0 = env.reset(seed=0)
    _, reward, _, _, info1 = env.step(env.action_space.sample())
    assert set(info0) == set(info1)
    for key in [*TERM_KEYS, "position_error", "velocity_error", "attitude_error", "rate_error",
                "delta_v", "is_success", "termination", "state", "target"]:
        assert key in info1
    assert reward == pytest.approx(sum(info1[k] for k in TERM_KEYS), abs=1e-12)
    assert info0["reward_ctrl"] == 0.0 and info0["delta_v"] == 0.0
    assert info0["position_error"] == pytest.approx(np.linalg.norm(info0["state"][L.P]
                                                                   - [100, 70, 50]))


def _rollout(env, seed, actions):
    out = [env.reset(seed=seed)]
    for a in actions:
        out.append(env.step(a))
    return out


def _assert_same(r1, r2):
    assert len(r1) == len(r2)
    for a, b in zip(r1, r2):
        assert gym.utils.env_checker.data_equivalence(a, b, exact=True)


def test_determinism_bit_for_bit(make):
    actions = np.random.default_rng(0).uniform(-1, 1, (60, 6)).astype(np.float32)
    _assert_same(_rollout(make(), 7, actions), _rollout(make(), 7, actions))
    r3 = _rollout(make(), 8, actions)
    assert not np.array_equal(r3[0][0], _rollout(make(), 7, actions[:0])[0][0])


def test_pickling_mid_episode(make):
    env = make(render_mode="rgb_array")
    env.reset(seed=3)
    actions = np.random.default_rng(1).uniform(-1, 1, (20, 6)).astype(np.float32)
    for a in actions[:10]:
        env.step(a)
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[10:]:
        assert gym.utils.env_checker.data_equivalence(env.step(a), clone.step(a), exact=True)


def test_bad_actions(make):
    env = make()
    env.reset(seed=0)
    for bad in ([np.nan, 0, 0, 0, 0, 0], [0, 0, np.inf, 0, 0, 0], [0, 0, 0, 0, 0, -np.inf]):
        with pytest.raises(ValueError, match="finite"):
            env.step(np.array(bad, dtype=np.float32))
    for shape in [(5,), (7,), (2, 6), (1, 6), ()]:
        with pytest.raises(ValueError, match="shape"):
            env.step(np.zeros(shape, dtype=np.float32))
    with pytest.raises(ValueError, match="numeric"):
        env.step(["a"] * 6)


def test_out_of_bound_actions_are_clipped(make):
    e1, e2 = make(), make()
    e1.reset(seed=4)
    e2.reset(seed=4)
    big = np.array([3.0, -2.0, 1.5, 10.0, -1.01, 0.5], dtype=np.float32)
    assert gym.utils.env_checker.data_equivalence(
        e1.step(big), e2.step(np.clip(big, -1, 1)), exact=True)


def test_step_before_reset_is_an_error():
    env = gym.make("Formation6DOF-v0").unwrapped
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, dtype=np.float32))


def test_state_matches_simulate(make):
    env = make()
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1.2, 1.2, (50, 6)).astype(np.float32)
    _, info = env.reset(seed=11)
    states = [info["state"]]
    for a in actions:
        states.append(env.step(a)[4]["state"])
    u = env.unwrapped
    applied = np.clip(actions.astype(np.float64), -1, 1) * u.action_scale
    traj = simulate(u.model_params, states[0], np.arange(51) * u.dt, force=applied[:, :3],
                    torque=applied[:, 3:], substeps=2)
    np.testing.assert_array_equal(np.array(states), traj.states)


def test_action_exponent_maps_the_action(make):
    """k = 3: action a applies sign(a) |a|^3 of the limits -- the same trajectory, bit for bit,
    as the linear env given the mapped action; delta-v and the effort terms see the mapping."""
    cubic, linear = make(actuators={"action_exponent": 3.0}), make()
    actions = np.random.default_rng(4).uniform(-1.3, 1.3, (40, 6)).astype(np.float32)
    mapped = np.array([[math.copysign(abs(v) ** 3, v) for v in row]  # libm pow, as the kernel
                       for row in np.clip(actions.astype(np.float64), -1, 1).tolist()])
    cubic.reset(seed=8)
    linear.reset(seed=8)
    for a, m in zip(actions, mapped, strict=True):
        ic = cubic.step(a)[4]
        il = linear.step(m)[4]
        np.testing.assert_array_equal(ic["state"], il["state"])
        assert ic["delta_v"] == il["delta_v"]
        assert ic["reward_ctrl"] == il["reward_ctrl"]
    assert not np.array_equal(mapped, np.clip(actions, -1, 1))


def test_seed_scenario_start_is_the_seeds(make):
    env = make(scenario="seed")
    _, info = env.reset(seed=0)
    _, x0 = seed_scenario(leader_mode="controlled")
    np.testing.assert_array_equal(info["state"], x0)


def test_reward_invariant_under_quaternion_sign(make):
    e1, e2 = make(), make()
    _, info = e1.reset(seed=2)
    x = info["state"].copy()
    x[L.Q_R] *= -1.0
    e2.reset(seed=2, options={"state": x})
    actions = np.random.default_rng(2).uniform(-1, 1, (30, 6)).astype(np.float32)
    for a in actions:
        o1, r1, t1, _, i1 = e1.step(a)
        o2, r2, t2, _, i2 = e2.step(a)
        assert np.array_equal(o1, o2) and r1 == r2 and t1 == t2
        assert all(i1[k] == i2[k] for k in TERM_KEYS)
        np.testing.assert_array_equal(i1["state"][L.Q_R], -i2["state"][L.Q_R])


def test_tumbling_ends_the_episode_and_never_pays(make):
    env = make()
    env.reset(seed=0)
    a = np.zeros(6, dtype=np.float32)
    a[5] = 1.0
    for k in range(1, 100):  # noqa: B007
        obs, reward, terminated, _, info = env.step(a)
        if terminated:
            break
    assert info["termination"] == "tumbling" and k <= TUMBLE_AFTER + 5
    assert env.observation_space.contains(obs)
    cfg = env.unwrapped.config.reward
    dense = reward - info["reward_terminal"]
    expected = (min(dense, 0.0) - cfg.max_reward) / (1.0 - cfg.terminal_gamma)
    assert info["reward_terminal"] == pytest.approx(expected)
    assert reward < dense / (1.0 - cfg.terminal_gamma)  # worse than keeping r forever
    assert not info["is_success"]


def _state_at(env, seed, p, v, q=None, w=(0.0, 0.0, 0.0)):
    _, info = env.reset(seed=seed)
    x = info["state"].copy()
    x[L.P], x[L.V], x[L.W_R] = p, v, w
    x[L.Q_R] = env.unwrapped.target_q if q is None else q
    return x


def test_collision_and_escape(make):
    env = make()
    x = _state_at(env, 0, [0.0, -2.6, 0.0], [0.0, 1.0, 0.0])
    env.reset(seed=0, options={"state": x})
    _, reward, terminated, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert terminated and info["termination"] == "collision" and info["distance_to_leader"] < 2
    x = _state_at(env, 0, [1099.5, 70.0, 50.0], [2.0, 0.0, 0.0])
    env.reset(seed=0, options={"state": x})
    obs, reward, terminated, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert terminated and info["termination"] == "escape" and info["position_error"] > 1000
    assert env.observation_space.contains(obs) and reward < -100


def test_nonfinite_state_keeps_the_last_finite_one():
    p = core.make_params(gym.make("Formation6DOF-v0").unwrapped.config)
    st = core.initial(np.random.default_rng(0), p, 2)
    bad = st.x.copy()
    bad[1, L.P] = np.nan
    res = core._run(st.x, bad, np.zeros((2, 6)), st, p, False)
    assert list(res.reason) == [0, core.NONFINITE] and list(res.terminated) == [False, True]
    np.testing.assert_array_equal(res.state.x[1], st.x[1])
    assert np.all(np.isfinite(res.observation)) and np.isfinite(res.reward).all()


def test_success_after_the_hold_time(make):
    env = make(task={"success_hold_time": 5.0})
    x = _state_at(env, 0, [100.0, 70.0, 50.0], [0.0, 0.0, 0.0])
    env.reset(seed=0, options={"state": x})
    flags = [env.step(np.zeros(6, dtype=np.float32))[4]["is_success"] for _ in range(6)]
    assert flags == [False] * 4 + [True, True]


def test_delta_v_accumulates(make):
    env = make()
    env.reset(seed=0)
    a = np.array([1.0, 0.0, 0.0, 0, 0, 0], dtype=np.float32)
    for _ in range(10):
        info = env.step(a)[4]
    assert info["delta_v"] == pytest.approx(10 * 0.5 / 100.0)


def test_rgb_array_frame(make):
    env = make(render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0


def test_reset_rejects_unknown_options(make):
    env = make()
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(seed=0, options={"foo": 1})
