"""FormationDock6DOF-v0: the checkers, the adapters' equality, the port geometry against
independent truth, the contact gate and the sub-step checks."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import formation_env  # noqa: F401  (registers the env)
from formation_env.dock.batch import DockBatch
from formation_env.dock.config import DockConfig
from formation_env.dock.envs import FormationDock6DOFEnv, FormationDockSB3VecEnv
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.task import docking as T

MODES = ("lvlh", "inertial", "tumbling")


def _single(**docking):
    return FormationDock6DOFEnv(docking=docking)


@pytest.mark.parametrize("mode", MODES)
def test_checkers_pass_with_warnings_as_errors(mode):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make("FormationDock6DOF-v0", docking={"target_attitude": mode})
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(_single(target_attitude=mode))


def _random_actions(seed, steps, n):
    return np.random.default_rng(seed).uniform(-1, 1, (steps, n, 6)).astype(np.float32)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_env_equals_single_envs_through_resets(mode):
    n, steps, kw = 3, 45, {"target_attitude": "tumbling", "max_episode_steps": 20}
    v = gym.make_vec("FormationDock6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point",
                     autoreset_mode=mode, docking=kw)
    singles = [_single(**kw) for _ in range(n)]
    obs, _ = v.reset(seed=11)
    assert np.array_equal(obs, np.array([s.reset(seed=11 + i)[0] for i, s in
                                         enumerate(singles)]))
    pending = np.zeros(n, dtype=bool)
    for a in _random_actions(0, steps, n):
        obs, rew, term, trunc, info = v.step(a)
        for i, s in enumerate(singles):
            if mode == "NextStep" and pending[i]:
                o, r, te, tr = s.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, inf = s.step(a[i])
                assert inf["range"] == (info["final_info"]["range"][i]
                                        if mode == "SameStep" and (te or tr)
                                        else info["range"][i])
                if mode == "SameStep" and (te or tr):
                    assert np.array_equal(info["final_obs"][i], o)
                    o = s.reset()[0]
            assert np.array_equal(obs[i], o) and rew[i] == r and term[i] == te
            assert trunc[i] == tr
        pending = term | trunc
    assert v.unwrapped.batch.t.max() < 20  # the episodes were reset along the way


def test_sb3_vecenv_equals_single_envs_through_resets():
    n, kw = 2, {"max_episode_steps": 15}
    venv = FormationDockSB3VecEnv(n, seed=3, docking=kw)
    singles = [_single(**kw) for _ in range(n)]
    obs = venv.reset()
    assert np.array_equal(obs, np.array([s.reset(seed=3 + i)[0] for i, s in
                                         enumerate(singles)]))
    for a in _random_actions(1, 35, n):
        obs, rew, done, infos = venv.step(a)
        for i, s in enumerate(singles):
            o, r, te, tr, _ = s.step(a[i])
            assert np.float32(r) == rew[i] and done[i] == (te or tr)
            if te or tr:
                assert np.array_equal(infos[i]["terminal_observation"], o)
                assert infos[i]["TimeLimit.truncated"] == (tr and not te)
                o = s.reset()[0]
            assert np.array_equal(obs[i], o)


def test_same_seed_same_trajectory():
    runs = []
    for _ in range(2):
        env = _single(target_attitude="tumbling")
        out = [env.reset(seed=5)[0]]
        for a in _random_actions(2, 25, 1):
            out.append(env.step(a[0])[0])
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])


# --- geometry against independent truth ------------------------------------------------------
def _propagate(batch, x, dt):
    out = np.empty_like(x)
    kernel.rk4_batch(x, np.zeros((x.shape[0], 6)), batch.dp.model, dt, 4, out)
    return out


@pytest.mark.parametrize("mode", MODES)
def test_port_rates_equal_the_derivative_of_the_propagated_offset(mode):
    """dvel (the offset's rate seen from the target body) and the closing speed against central
    differences of the offset and the range along the physics core's own trajectory."""
    env = _single(target_attitude=mode, start_rate_noise_deg=2.0)
    env.reset(seed=2)
    b, h = env.batch, 1e-3
    x = b.x.copy()
    ps, ahead, back = (b.port_state(_propagate(b, x, dt)) if dt else b.port_state(x)
                       for dt in (0.0, h, -h))
    fd = (ahead.delta - back.delta) / (2 * h)
    np.testing.assert_allclose(ps.dvel, fd, rtol=0, atol=1e-7)
    np.testing.assert_allclose(ps.closing, -(ahead.range - back.range) / (2 * h), atol=1e-7)
    if mode == "tumbling":  # the rates are not trivial: the target turns at 2 deg/s
        assert np.linalg.norm(ps.w_bl) > 0.03


def _docked_state(env, delta, dvel, q_r=None):
    """A held-target state with the port offset delta and its rate dvel (target body = LVLH),
    the chaser at q_r (default the docked attitude), no relative rotation."""
    b = env.batch
    x = b.x.copy()[0]
    g = b.dp.geometry
    q_r = g.q_dock if q_r is None else np.asarray(q_r, float)
    x[L.Q_R] = q_r
    x[L.W_R] = 0.0
    x[L.P] = g.r_t + np.asarray(delta, float) - T.mv(T.dcm(q_r[None]), g.r_c[None])[0]
    x[L.V] = dvel
    return x


def test_the_docked_pose_has_zero_offset():
    env = _single()
    env.reset(seed=0)
    env.reset(options={"state": _docked_state(env, [0, 0, 0], [0, 0, 0])})
    ps = env.batch.port_state()
    assert np.abs(ps.delta).max() < 1e-12 and ps.theta[0] < 1e-7


@pytest.mark.parametrize("speed, lateral, angle_deg, docked", [
    (0.03, 0.01, 0.0, True),      # inside the gate
    (0.08, 0.01, 0.0, False),     # too fast
    (0.005, 0.01, 0.0, False),    # too slow
    (0.03, 0.01, 3.0, False),     # attitude off by 3 deg > 2 deg
])
def test_contact_inside_the_gate_docks_and_outside_collides(speed, lateral, angle_deg, docked):
    env = _single()
    env.reset(seed=0)
    half = np.deg2rad(angle_deg) / 2
    q = [np.cos(half), 0.0, 0.0, np.sin(half)]
    s0 = 0.5 * speed  # the face is reached within the step
    x = _docked_state(env, [lateral, -s0, 0.0], [0.0, speed, 0.0], q)
    env.reset(options={"state": x})
    _, reward, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
    assert term and not trunc and info["is_success"] == docked
    assert info["termination"] == ("" if docked else "collision")
    assert abs(info["contact_lateral"] - lateral) < 2e-3
    assert abs(info["contact_speed"] - speed) < 1e-3
    assert (reward > 0) == docked  # docking pays r_max / (1 - gamma), a failure never pays


# --- sub-step checks ----------------------------------------------------------------------------
def _fly_through(docking, start_c, velocity):
    """One step of one RK4 substep from a held-target state whose port offset from the target's
    centre of mass is start_c, moving at velocity (LVLH = target body): (info, the offsets from
    the centre of mass at both ends of the step)."""
    env = FormationDock6DOFEnv(scenario={"substeps": 1}, docking=docking)
    env.reset(seed=0)
    g = env.batch.dp.geometry
    x = _docked_state(env, np.asarray(start_c, float) - g.r_t, velocity)
    env.reset(options={"state": x})
    c0 = env.batch.port_state().delta[0] + g.r_t
    info = env.step(np.zeros(6, dtype=np.float32))[4]
    c1 = env.batch.port_state().delta[0] + g.r_t
    return info, c0, c1


FAST = {"speed_limit_base": 100.0, "start_range": [60.0, 70.0]}


@pytest.mark.parametrize("miss, expected", [(4.0, "keep_out"), (10.5, "")])
def test_keep_out_crossed_and_left_within_one_step_is_caught(miss, expected):
    docking = {**FAST, "corridor_range": 3.0, "keep_out_radius": 10.0}
    info, c0, c1 = _fly_through(docking, [-11.0, miss, 0.0], [22.0, 0.0, 0.0])
    # both ends of the step lie outside the sphere: only the sub-step check can see it
    assert np.linalg.norm(c0) > 10.0 and np.linalg.norm(c1) > 10.0
    assert info["termination"] == expected


@pytest.mark.parametrize("offset, expected", [(5.0, "corridor"), (25.0, "")])
def test_corridor_reach_crossed_and_left_within_one_step_is_caught(offset, expected):
    docking = {**FAST, "keep_out_radius": 0.0}
    g = T.geometry(DockConfig())
    start = np.array([-25.0, offset, 0.0]) + g.r_t  # offset behind the port face (s < 0)
    info, c0, c1 = _fly_through(docking, start, [50.0, 0.0, 0.0])
    assert np.linalg.norm(c0 - g.r_t) > 20.0 and np.linalg.norm(c1 - g.r_t) > 20.0
    assert info["termination"] == expected


def test_segment_events_chord_geometry():
    """The chord test on hand-made port states: a chord through the corridor's reach outside
    the corridor, one inside the corridor, one that stops short."""
    g = T.geometry(DockConfig())
    a_t = g.a_t

    def ps(delta):
        delta = np.asarray(delta, float)[None]
        z = np.zeros(1)
        s = T.dot(delta, a_t[None])
        lat = delta - s[:, None] * a_t
        return T.PortState(delta, np.zeros((1, 3)), None, None, np.zeros((1, 3)), s, lat,
                           T.norm(lat), T.norm(delta), z, z, None, None, z, None, z)

    along, x = 30.0 * a_t, np.array([1.0, 0.0, 0.0])
    cases = [(along - 30 * x, 0.1 * along + 25 * x, T.CORRIDOR),
             (along, along * 0.5, 0),
             (along - 30 * x, along - 25 * x, 0)]
    for start, end, code in cases:
        assert T.segment_events(ps(start), ps(end), g).code[0] & T.CORRIDOR == code


# --- input checks --------------------------------------------------------------------------------
def test_bad_actions_are_refused_with_clear_errors():
    env = _single()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0, 0, 0], dtype=np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    with pytest.raises(RuntimeError, match="reset"):
        _single().step(np.zeros(6))


@pytest.mark.parametrize("kwargs, match", [
    ({"docking": {"corridor_half_angle_deg": 95.0}}, r"docking\.corridor_half_angle_deg"),
    ({"docking": {"docked_quaternion": [0.9, 0.0, 0.0, 0.0]}}, "unit quaternion"),
    ({"docking": {"target_port_axis": [0.0, 0.5, 0.0]}}, "unit vector"),
    ({"docking": {"docked_quaternion": [0.0, 0.0, 0.0, 1.0]}}, "-target_port_axis"),
    ({"docking": {"start_range": [10.0, 100.0]}}, "corridor_range"),
    ({"docking": {"gate_speed": [0.05, 0.01]}}, "gate_speed"),
    ({"docking": {"target_attitude": "spinning"}}, "target_attitude"),
    ({"scenario": {"leader_attitude": "rigid"}}, "docking.target_attitude"),
    ({"scenario": {"actuators": {"force_frame": "lvlh"}}}, "body"),
    ({"task": {}}, "unknown argument 'task'"),
])
def test_bad_config_names_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FormationDock6DOFEnv(**kwargs)


def test_docs_docking_config_md_is_generated_from_the_schema():
    from pathlib import Path

    from formation_env.dock.config import config_tables

    docs = Path(__file__).resolve().parents[2] / "docs" / "docking_config.md"
    assert docs.read_text() == config_tables(), (
        "docs/docking_config.md is stale: python -m formation_env.dock.config > "
        "docs/docking_config.md")


def test_start_states_follow_the_configured_ranges():
    cfg = DockConfig().replace(docking={"target_attitude": "tumbling",
                                        "target_attitude_range_deg": 90.0})
    b = DockBatch(cfg, 200)
    b.rngs = [np.random.default_rng(i) for i in range(200)]
    b.reset_rows(np.arange(200))
    ps = b.port_state()
    d = cfg.docking
    assert ps.range.min() >= d.start_range[0] and ps.range.max() <= d.start_range[1]
    angle = np.degrees(np.arccos(ps.s / ps.range))
    assert angle.max() <= d.start_cone_deg + 1e-9 and angle.max() > 0.8 * d.start_cone_deg
    rate = np.degrees(T.norm(ps.w_bl))  # the spin relative to LVLH, 2 deg/s, random axes
    np.testing.assert_allclose(rate, d.tumble_rate_deg, rtol=0.05)
    assert np.degrees(ps.theta).max() <= np.sqrt(3) * d.start_attitude_noise_deg + 1e-9


def test_reward_is_the_sum_of_its_terms_in_info():
    env = _single(target_attitude="tumbling")
    env.reset(seed=4)
    for a in _random_actions(3, 10, 1):
        _, reward, _, _, info = env.step(a[0])
        terms = [info[f"reward_{name}"] for name in T.TERM_NAMES]
        assert reward == pytest.approx(sum(terms), rel=1e-12, abs=1e-12)
        assert info["reward_time"] < 0 and info["reward_range_kernel"] >= 0
