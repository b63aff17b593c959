"""scenario="realistic": each navigation, actuator and dispersion model does what it claims."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence

from formation_env import core, pipeline, realism
from formation_env.config import EnvConfig, load_config, make_config
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_conj, quat_mul, quat_to_rotvec
from formation_env.envs.formation import Formation6DOFEnv

DEG = math.pi / 180.0
NAV = {"position_noise": 0.05, "velocity_noise": 0.002, "attitude_noise_deg": 0.02,
       "rate_noise_deg": 0.004, "position_bias": 0.5, "velocity_bias": 0.01,
       "attitude_bias_deg": 0.1, "rate_bias_deg": 0.02}
SIGMA = np.repeat([0.05, 0.002, 0.02 * DEG, 0.004 * DEG], 3)


def _env(**kw):
    return Formation6DOFEnv(**kw)


def _errors(measured, true):
    """(12,) measured - true: position, velocity, attitude (rotation vector), rate."""
    dq = quat_mul(quat_conj(true[L.Q_R]), measured[L.Q_R])
    return np.concatenate([measured[L.P] - true[L.P], measured[L.V] - true[L.V],
                           quat_to_rotvec(dq), measured[L.W_R] - true[L.W_R]])


def _fly(env, steps, seed=0, action=None):
    """Observations, infos and plant states of ``steps`` steps from a reset with ``seed``."""
    obs, info = env.reset(seed=seed)
    out = [(obs, info, env.unwrapped.plant.state[0])]
    a = np.zeros(6) if action is None else action
    for _ in range(steps):
        obs, r, _, _, info = env.step(a)
        info["reward"] = r
        out.append((obs, info, env.unwrapped.plant.state[0]))
    return out


def test_every_option_is_off_by_default_and_on_in_realistic():
    default = load_config("default")
    assert not realism.enabled(default) and not realism.enabled(EnvConfig())
    default_pipeline = _env()._pipeline  # the fused ideal step
    assert type(default_pipeline) is pipeline.Pipeline
    assert (default_pipeline.actuators, default_pipeline.sensors) == ("ideal", "ideal")
    sc = load_config("realistic").scenario
    assert realism.enabled(load_config("realistic"))
    real = _env(scenario="realistic")._pipeline
    assert type(real) is pipeline.RealisticPipeline
    assert (real.actuators, real.sensors) == ("realistic", "navigation")
    assert not (sc.navigation.perfect or sc.actuators.perfect or sc.dispersion.perfect)
    assert sc.navigation.delay and sc.actuators.pulse_width > 0


def test_options_are_validated_fields_with_ranges():
    for kw, field in (({"navigation": {"position_noise": -1.0}}, "navigation.position_noise"),
                      ({"actuators": {"misalignment_deg": 20.0}}, "actuators.misalignment_deg"),
                      ({"dispersion": {"mass_pct": 60.0}}, "dispersion.mass_pct"),
                      ({"actuators": {"pulse_width": 2.0}}, "actuators.pulse_width")):
        with pytest.raises(ValueError, match=field.replace(".", r"\.")):
            make_config(**kw)


def test_start_states_are_the_default_envs_with_the_same_seed():
    # the models draw from a spawned generator: the env's own stream is untouched
    for seed in (0, 7):
        _, a = _env().reset(seed=seed)
        _, b = _env(scenario="realistic").reset(seed=seed)
        assert np.array_equal(a["state"], b["state"]) and np.array_equal(a["target"], b["target"])


def test_navigation_noise_has_the_episode_bias_as_mean_and_sigma_as_std():
    env = _env(navigation=NAV)
    steps = 3000
    run = _fly(env, steps, seed=3)
    bias = env._pipeline.episode.bias[0]
    err = np.array([_errors(m, info["state"]) for _, info, m in run])
    assert np.all(np.abs(bias) > 0)
    # mean ~ bias to within 7 standard errors (each component's deviation is ~|N(0, 1)| SE,
    # the largest of the 12 ~2; 7 SE is 6 mm in position, so a bias off by more still fails),
    # std ~ sigma to within 5 %
    assert np.all(np.abs(err.mean(0) - bias) < 7 * SIGMA / math.sqrt(len(err)))
    assert np.allclose(err.std(0), SIGMA, rtol=0.05)
    # the bias is drawn again at each reset
    env.reset()
    assert not np.allclose(env._pipeline.episode.bias[0], bias)


def test_navigation_bias_varies_across_episodes_with_its_sigma():
    env = _env(navigation=NAV)
    p = env._pipeline.params
    # each reset draws the episode anew (draw_episode) and the bias is its draws' one
    biases = []
    for seed in range(5):
        env.reset(seed=seed)
        ep = env._pipeline.episode
        assert np.array_equal(ep.bias, realism.episode(ep.draws, p).bias)
        biases.append(ep.bias[0])
    assert len({tuple(b) for b in biases}) == len(biases)
    # the spread, over many episodes' draws in one call: the std's relative standard error
    # is 1 / sqrt(2 n) = 1.1 % at n = 4000, so 10 % is ~9 SE
    rng = np.random.default_rng(0)
    draws = np.array([realism.draw_episode(rng) for _ in range(4000)])
    sigma_b = np.repeat([0.5, 0.01, 0.1 * DEG, 0.02 * DEG], 3)
    assert np.allclose(realism.episode(draws, p).bias.std(0), sigma_b, rtol=0.1, atol=0)


def test_observation_is_the_measured_states_reward_and_success_the_true_ones():
    nav = dict(NAV, position_bias=5.0)
    ideal, noisy = _fly(_env(), 60, seed=5), _fly(_env(navigation=nav), 60, seed=5)
    p = core.make_params(make_config(navigation=nav))
    for (o_i, i_i, _), (o_n, i_n, m) in zip(ideal, noisy):
        # the same true trajectory, reward terms, errors and success, bit for bit
        assert data_equivalence(i_i, i_n, exact=True)
        assert not np.array_equal(o_i, o_n)
        st = core.State(m[None], i_n["target"][None], None, None, np.zeros(1, dtype=np.int64))
        assert np.array_equal(o_n, core.observe(st.x, st.target, st.t, p)[0])
    rows = np.array([info["position_error"] for _, info, _ in noisy])
    true = np.array([np.linalg.norm(info["state"][L.P] - info["target"][:3])
                     for _, info, _ in noisy])
    assert np.allclose(rows, true, rtol=0, atol=1e-12)


def test_delay_shows_the_previous_steps_measurement():
    now = _fly(_env(navigation=NAV), 30, seed=2)
    late = _fly(_env(navigation=dict(NAV, delay=True)), 30, seed=2)
    assert np.array_equal(late[0][0], now[0][0])
    for k in range(1, 31):
        assert np.array_equal(late[k][0], now[k - 1][0])
        assert np.array_equal(late[k][2], now[k - 1][2])
        assert data_equivalence(late[k][1], now[k][1], exact=True)  # the truth is not delayed


def test_pulse_rounding_delivers_whole_minimum_impulse_bits():
    cfg = make_config(actuators={"pulse_width": 0.1})
    p = core.make_params(cfg)
    ep = realism.episode(np.zeros((5, realism.EPISODE_SIZE)), p)
    a = np.array([[0.123, -0.56, 0.04, 0.3, 0.0, 0.0], [1.0, -1.0, 0.96, 0.0, 0.0, 0.0],
                  [0.0, 0.049, 0.051, 0.0, 0.0, 0.0], [0.5, 0.25, -0.75, 0.0, 0.0, 0.0],
                  [0.01, 0.99, 0.149, 0.0, 0.0, 0.0]])
    cmd, U = realism.actuate(a, ep, np.zeros((5, realism.NOISE_SIZE)), p)
    mib = cfg.scenario.actuators.max_force * 0.1  # N s
    bits = U[:, :3] * p.dt / mib
    assert np.allclose(bits, np.rint(bits), atol=1e-12)
    assert np.allclose(cmd[:, :3], np.round(a[:, :3], 1), atol=1e-12)
    assert np.array_equal(cmd[:, 3:], a[:, 3:])  # the torque is not quantised
    # the delta-v counts the delivered on-time
    env = _env(actuators={"pulse_width": 0.1})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.123, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert info["delta_v"] == pytest.approx(0.5 * 0.1 / 100.0, rel=1e-12)


def test_thrust_error_and_misalignment_are_applied_to_the_delivered_force():
    act = {"thrust_error_pct": 10.0, "misalignment_deg": 5.0}
    cfg = make_config(actuators=act)
    env = _env(actuators=act)
    p = core.make_params(cfg)
    factors = []
    for seed in range(40):
        env.reset(seed=seed)
        ep = env._pipeline.episode
        factors.append(ep.thrust[0])
        R = ep.misalignment[0]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        angle = math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1))
        assert angle <= 5.0 * DEG + 1e-12
        f = np.array([0.3, -0.2, 0.1])
        _, U = realism.actuate(np.r_[f, 0, 0, 0][None], ep, np.zeros((1, 15)), p)
        assert np.allclose(U[0, :3], R @ (ep.thrust[0] * f * 0.5), rtol=0, atol=1e-15)
        # and the dynamics receive that force: the env's step equals the core's under U
        st = env.unwrapped._state
        res = env._pipeline.step(st, np.r_[f, 0.1, 0, 0][None])
        ref = core.step_given_input(st, np.r_[f, 0.1, 0, 0][None],
                                    np.r_[U[0, :3], 1e-5, 0, 0][None], p, ep.model)
        assert np.array_equal(res.state.x, ref.state.x)
    factors = np.array(factors)
    # the factors vary: U(0.9, 1.1) has std 0.1 / sqrt(3) = 0.058; a quarter of it
    assert np.all((factors >= 0.9) & (factors <= 1.1)) and factors.std() > 0.015


def test_torque_noise_has_its_sigma():
    cfg = make_config(actuators={"torque_noise": 2e-6})
    p = core.make_params(cfg)
    n = 40_000
    ep = realism.episode(np.zeros((n, realism.EPISODE_SIZE)), p)
    rng = np.random.default_rng(0)
    tau = realism.actuate(np.zeros((n, 6)), ep, rng.standard_normal((n, realism.NOISE_SIZE)),
                          p)[1]
    assert np.array_equal(tau[:, :3], np.zeros((n, 3)))
    # standard errors at n = 40 000: 0.35 % of sigma for the std, 0.5 % for the mean; the
    # bounds are ~14 and 10 of them
    assert np.allclose(tau[:, 3:].std(0), 2e-6, rtol=0.05, atol=0)
    assert np.all(np.abs(tau[:, 3:].mean(0)) < 0.05 * 2e-6)


def test_dispersed_parameters_lie_in_their_ranges_vary_and_drive_the_dynamics():
    disp = {"mass_pct": 5.0, "inertia_pct": 10.0, "cp_offset": 0.01,
            "drag_coefficient_pct": 20.0}
    env = _env(dispersion=disp, follower={"cp_offset": [0.0, 0.01, 0.0]},
               perturbations={"drag_torque": True})
    nominal = env.unwrapped.params
    rows = []
    for seed in range(60):
        env.reset(seed=seed)
        m = env._pipeline.episode.model[0]
        rows.append(m)
        # the controllers' model is the nominal one
        assert np.array_equal(env.unwrapped.plant.packed_model[0], nominal)
        J = m[L.J_F].reshape(3, 3)
        assert np.allclose(J @ m[L.JINV_F].reshape(3, 3), np.eye(3), atol=1e-12)
    rows = np.array(rows)
    mass = rows[:, L.M_F] / nominal[L.M_F]
    inertia = rows[:, L.J_F][:, [0, 4, 8]] / nominal[L.J_F][[0, 4, 8]]
    cp = rows[:, L.CP_F] - nominal[L.CP_F]
    cda = rows[:, L.CDA_F] / nominal[L.CDA_F]
    for value, lo, hi in ((mass, 0.95, 1.05), (inertia, 0.9, 1.1), (cp, -0.01, 0.01),
                          (cda, 0.8, 1.2)):
        assert np.all((value >= lo) & (value <= hi))
        assert np.all(np.std(value, 0) > 0.2 * (hi - lo) / 4)  # drawn anew each episode
    # the leader and the rest of the model are nominal
    keep = np.ones(L.PARAM_SIZE, bool)
    for sl in (L.M_F, L.J_F, L.JINV_F, L.CP_F, L.CDA_F):
        keep[sl] = False
    assert np.array_equal(rows[:, keep], np.broadcast_to(nominal[keep], rows[:, keep].shape))
    # the true parameters drive the dynamics: the step equals the core's with that row
    st = env.unwrapped._state
    res = env._pipeline.step(st, np.full((1, 6), 0.2))
    p = env.unwrapped._p
    ref = core.step_given_input(st, np.full((1, 6), 0.2), np.full((1, 6), 0.2) * p.action_scale,
                                p, env._pipeline.episode.model)
    nom = core.step(st, np.full((1, 6), 0.2), p)
    assert np.array_equal(res.state.x, ref.state.x)
    assert not np.array_equal(res.state.x, nom.state.x)


def test_same_seed_same_trajectory_and_the_vector_env_equals_single_envs():
    a, b = _env(scenario="realistic"), _env(scenario="realistic")
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (80, 6))
    for env in (a, b):
        env.reset(seed=11)
    for t in range(80):
        assert data_equivalence(a.step(actions[t]), b.step(actions[t]), exact=True)
    o1, _ = a.reset(seed=12)
    o2, _ = a.reset(seed=11)
    assert not np.array_equal(o1, o2)
    n = 3
    ours = gym.make_vec("Formation6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        max_episode_steps=25, scenario="realistic")
    ref = gym.make_vec("Formation6DOF-v0", num_envs=n, vectorization_mode="sync",
                       max_episode_steps=25, scenario="realistic")
    assert data_equivalence(ours.reset(seed=4), ref.reset(seed=4), exact=True)
    acts = np.random.default_rng(2).uniform(-1, 1, (60, n, 6)).astype(np.float32)
    for t in range(60):  # two auto-resets each
        assert data_equivalence(ours.step(acts[t]), ref.step(acts[t]), exact=True), t
        assert np.array_equal(ours.unwrapped.plant.state,
                              np.concatenate([e.unwrapped.plant.state for e in ref.envs]))


def test_sb3_vecenv_equals_dummy_vec_env_of_single_envs():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from formation_env.envs.sb3 import FormationSB3VecEnv

    n, limit = 3, 20
    ours = FormationSB3VecEnv(n, seed=8, max_episode_steps=limit, scenario="realistic")
    ref = DummyVecEnv([lambda: gym.make("Formation6DOF-v0", max_episode_steps=limit,
                                        scenario="realistic")] * n)
    ref.seed(8)
    assert data_equivalence(ours.reset(), ref.reset(), exact=True)
    acts = np.random.default_rng(3).uniform(-1, 1, (50, n, 6)).astype(np.float32)
    for t in range(50):
        o1, r1, d1, i1 = ours.step(acts[t])
        o2, r2, d2, i2 = ref.step(acts[t])
        assert data_equivalence((o1, r1, d1), (o2, r2, d2), exact=True), t
        for a, b in zip(i1, i2):
            assert np.array_equal(a["state"], b["state"])
            if "terminal_observation" in b:
                assert np.array_equal(a["terminal_observation"], b["terminal_observation"])


def test_the_multi_follower_env_steps_through_the_realistic_models():
    # it used to refuse them (it stepped through core.step and would have ignored them); its
    # rows step through the pipeline now (tests/multi/test_realistic.py: what they do there)
    from formation_env.multi.batch import make_batch

    assert type(make_batch(scenario="realistic").pipeline) is pipeline.RealisticPipeline
    assert type(make_batch(navigation={"position_noise": 0.1}).pipeline) is \
        pipeline.RealisticPipeline
    assert type(make_batch().pipeline) is pipeline.Pipeline  # the default: the fused step
