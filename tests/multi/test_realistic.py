"""scenario="realistic" in the multi-follower env: each follower's own navigation, actuator and
dispersion models, through the step pipeline (formation_env.pipeline)."""

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

from formation_env import core, pipeline, realism
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_conj, quat_mul, quat_to_rotvec
from formation_env.multi import formation as F
from formation_env.multi.batch import make_batch
from formation_env.multi.vec import FormationMultiVecEnv

DEG = math.pi / 180.0
#: white noise only (no bias): the errors have mean zero and these 1-sigmas
NAV = {"position_noise": 0.05, "velocity_noise": 0.002, "attitude_noise_deg": 0.02,
       "rate_noise_deg": 0.004}
SIGMA = np.repeat([0.05, 0.002, 0.02 * DEG, 0.004 * DEG], 3)
#: the velocity guidance errors' columns of a follower's observation (no randomised target)
V_GUIDE = slice(core.O_V_GUIDE.start - core.OBS_TARGET, core.O_V_GUIDE.stop - core.OBS_TARGET)


def _errors(measured, true):
    """(rows, 12) measured - true: position, velocity, attitude (rotation vector), rate."""
    dq = quat_mul(quat_conj(true[:, L.Q_R]), measured[:, L.Q_R])
    return np.concatenate([measured[:, L.P] - true[:, L.P], measured[:, L.V] - true[:, L.V],
                           quat_to_rotvec(dq), measured[:, L.W_R] - true[:, L.W_R]], 1)


def _vec_rollout(seed, steps=60, **kw):
    venv = FormationMultiVecEnv(2, seed=seed, max_episode_steps=25, scenario="realistic", **kw)
    rng = np.random.default_rng(0)
    out = [venv.reset()]
    for _ in range(steps):
        obs, reward, done, infos = venv.step(rng.uniform(-1, 1, (venv.num_envs, 6)))
        out.append((obs, reward, done, np.stack([info["state"] for info in infos]),
                    venv.plant.state))
    return out


def test_the_realistic_multi_env_runs_and_is_seeded_bit_for_bit():
    a, b, c = _vec_rollout(4), _vec_rollout(4), _vec_rollout(5)
    assert data_equivalence(a, b, exact=True)
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[-1][3], c[-1][3])
    assert sum(step[2].all() for step in a[1:]) == 2  # both formations ended twice (25 steps)
    venv = FormationMultiVecEnv(1, seed=0, scenario="realistic")
    assert type(venv._batch.pipeline) is pipeline.RealisticPipeline
    assert type(FormationMultiVecEnv(1, seed=0)._batch.pipeline) is pipeline.Pipeline


def test_the_parallel_env_equals_its_formation_of_the_vec_env():
    pytest.importorskip("pettingzoo")
    from formation_env.multi import parallel_env

    venv = FormationMultiVecEnv(2, seed=6, scenario="realistic")
    env = parallel_env(scenario="realistic")
    obs = venv.reset()
    own, _ = env.reset(seed=7)  # formation 1 of the vec env: seed 6 + 1
    rng = np.random.default_rng(1)
    for t in range(30):
        assert np.array_equal(obs[3:], np.stack(list(own.values()))), t
        actions = rng.uniform(-1, 1, (6, 6))
        obs, reward, _, _ = venv.step(actions)
        own, rewards, *_ = env.step(dict(zip(env.agents, actions[3:])))
        assert np.array_equal(reward[3:], np.float32(list(rewards.values())))


def test_observations_differ_from_the_true_state_by_each_followers_navigation_noise():
    ideal, noisy = make_batch(1), make_batch(1, navigation=NAV)
    outs = [b.reset([0], [np.random.default_rng(3)]) for b in (ideal, noisy)]
    p, dim = noisy.params, noisy.params.obs_dim
    errors = []
    for t in range(400):
        if t:
            outs = [b.step(np.full((3, 6), 0.01)) for b in (ideal, noisy)]
        o_i, o_n = outs
        # the same true trajectory and reward (the coupling terms' too), bit for bit
        assert np.array_equal(o_i.res.state.x, o_n.res.state.x)
        assert np.array_equal(o_i.reward, o_n.reward)
        assert np.array_equal(o_i.min_separation, o_n.min_separation)
        # the observation is the measured states': the core's and the neighbours' features
        m, st = noisy.pipeline.measured, o_n.res.state
        assert np.array_equal(o_n.observation[:, :dim], core.observe(m, st.target, st.t, p))
        d = F.pair_distances(m[None, :, L.P])
        nb = F.neighbour_features(m[None], d, 2, 10.0, float(p.coef[core.K.O_VEL]),
                                  float(p.coef[core.K.O_CLIP]))[0]
        assert np.array_equal(o_n.observation[:, dim:], nb)
        assert not np.array_equal(o_n.observation, o_i.observation)
        assert np.array_equal(o_i.observation[:, :dim], o_i.res.observation)
        errors.append(_errors(m, st.x))
    err = np.array(errors)  # (steps, followers, 12)
    flat = err.reshape(-1, 12)
    assert np.all(np.abs(flat.mean(0)) < 4 * SIGMA / math.sqrt(len(flat)))
    assert np.allclose(flat.std(0), SIGMA, rtol=0.06)
    for i in range(3):  # each follower's own noise: uncorrelated with the others'
        j = (i + 1) % 3
        assert abs(np.corrcoef(err[:, i, 0], err[:, j, 0])[0, 1]) < 0.15


def test_the_avoidance_field_is_paid_on_the_true_states_and_observed_on_the_measured_ones():
    kw = {"avoidance_speed": 0.3, "avoidance_radius": 25.0,
          "observation": {"guidance_features": True}}
    ideal, noisy = make_batch(1, **kw), make_batch(1, navigation=NAV | {"position_bias": 2.0}, **kw)
    outs = [b.reset([0], [np.random.default_rng(4)]) for b in (ideal, noisy)]
    coef = noisy.params.coef
    scale, clip = coef[core.K.O_VEL], coef[core.K.O_CLIP]
    rng = np.random.default_rng(5)
    for t in range(20):
        if t:
            a = rng.uniform(-0.2, 0.2, (3, 6))
            outs = [b.step(a) for b in (ideal, noisy)]
        o_i, o_n = outs
        assert np.array_equal(o_i.reward, o_n.reward)  # the reward's field: the true states'
        assert np.array_equal(o_i.avoidance, o_n.avoidance)
        m, st = noisy.pipeline.measured, o_n.res.state
        va = F.avoidance_velocity(m[None, :, L.P], F.pair_distances(m[None, :, L.P]), 25.0,
                                  0.3)[0]
        on = (va != 0.0).any(-1)
        assert on.any()  # the followers start 15 m apart: within the field
        assert np.array_equal(o_n.observation[:, -3:],
                              np.clip(va / scale, -clip, clip).astype(np.float32))
        g = F.guidance_error(m, st.target[:, :3], coef) - va
        assert np.array_equal(o_n.observation[on][:, V_GUIDE],
                              np.clip(g[on] / scale, -clip, clip).astype(np.float32))
        assert not np.array_equal(o_n.observation[:, -3:], o_i.observation[:, -3:])


def test_each_followers_actuator_errors_change_its_trajectory():
    act = {"thrust_error_pct": 10.0, "misalignment_deg": 5.0}
    ideal, real = make_batch(1), make_batch(1, actuators=act)
    starts = [b.reset([0], [np.random.default_rng(8)]) for b in (ideal, real)]
    assert np.array_equal(starts[0].res.state.x, starts[1].res.state.x)  # the same start
    ep = real.pipeline.episode
    assert not np.array_equal(ep.thrust[0], ep.thrust[1])  # drawn per follower
    action = np.tile([0.4, -0.3, 0.2, 0.0, 0.0, 0.0], (3, 1))
    p = real.params
    before = real.state
    out = real.step(action)
    # every follower flew its own delivered force: R_i diag(1 + e_i) F
    applied = np.clip(action, -1, 1)
    cmd, U = realism.actuate(applied, ep, np.zeros((3, realism.NOISE_SIZE)), p)
    for i in range(3):
        assert np.allclose(U[i, :3], ep.misalignment[i] @ (ep.thrust[i] * applied[i, :3]
                                                           * p.action_scale[:3]), atol=1e-15)
    ref = core.step_given_input(before, cmd, U, p, ep.model)
    assert np.array_equal(out.res.state.x, ref.state.x)
    nominal = ideal.step(action)
    for _ in range(20):
        out, nominal = real.step(action), ideal.step(action)
    gap = np.linalg.norm(out.res.state.x[:, L.P] - nominal.res.state.x[:, L.P], axis=1)
    assert np.all(gap > 1e-4)


def test_the_leader_columns_stay_equal_and_known_in_the_realistic_scenario():
    batch = make_batch(2, scenario="realistic", formation="tetrahedron")
    batch.reset([0, 1], [np.random.default_rng(0), np.random.default_rng(1)])
    rng = np.random.default_rng(2)
    for _ in range(50):
        before = batch.state.x.copy()
        out = batch.step(rng.uniform(-1, 1, (8, 6)))
    x = out.res.state.x
    for g in (0, 1):
        rows = x[4 * g: 4 * g + 4, F.LEADER]
        assert np.array_equal(rows, np.broadcast_to(rows[0], rows.shape))
    # the measurement shown is one step old (navigation.delay); the leader's part is the truth
    assert batch.spec.config.scenario.navigation.delay
    assert np.array_equal(batch.pipeline.measured[:, F.LEADER], before[:, F.LEADER])
    assert not np.array_equal(batch.pipeline.measured[:, L.P], before[:, L.P])


def test_the_plant_shows_the_measured_states_as_the_single_envs_does():
    """What a controller reads (plant.state) is what the followers observe: the measured
    states under navigation errors, the true ones without."""
    real = FormationMultiVecEnv(1, seed=3, navigation=NAV)
    ideal = FormationMultiVecEnv(1, seed=3)
    real.reset()
    ideal.reset()
    assert np.array_equal(real.plant.state, real._batch.pipeline.measured)
    assert not np.array_equal(real.plant.state, real._batch.state.x)
    assert np.array_equal(ideal.plant.state, ideal._batch.state.x)
