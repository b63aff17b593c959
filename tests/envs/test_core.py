"""The functional core: purity, consistency of the piecewise functions, bounds, q ~ -q."""

import pickle

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env import core
from formation_env.config import make_config
from formation_env.dynamics import layout as L

PARAMS = core.make_params(make_config())
PARAMS_RT = core.make_params(make_config(task={"randomize_target": True}))


def test_step_is_pure_and_consistent():
    s0 = core.initial(np.random.default_rng(0), PARAMS, 5)
    copies = [a.copy() for a in s0]
    a = np.random.default_rng(1).uniform(-1, 1, (5, 6))
    res = core.step(s0, a, PARAMS)
    for before, after in zip(copies, s0):
        np.testing.assert_array_equal(before, after)
    r, terms = core.reward(s0, a, res.state, PARAMS)
    np.testing.assert_array_equal(r, res.reward)
    np.testing.assert_array_equal(terms, res.terms)
    np.testing.assert_array_equal(core.observation(res.state, PARAMS), res.observation)
    term, _ = core.terminal(res.state, PARAMS)
    np.testing.assert_array_equal(term, res.terminated)
    assert res.observation.dtype == np.float32 and res.observation.shape == (5, 27)


def test_batched_rows_equal_single_rows():
    s0 = core.initial(np.random.default_rng(0), PARAMS, 4)
    a = np.random.default_rng(1).uniform(-1, 1, (4, 6))
    res = core.step(s0, a, PARAMS)
    for i in range(4):
        si = core.State(*(f[i:i + 1] for f in s0))
        ri = core.step(si, a[i:i + 1], PARAMS)
        np.testing.assert_array_equal(ri.observation[0], res.observation[i])
        np.testing.assert_array_equal(ri.record[0], res.record[i])
        np.testing.assert_array_equal(ri.state.x[0], res.state.x[i])


def test_initial_follows_the_config():
    rng = np.random.default_rng(3)
    s = core.initial(rng, PARAMS_RT, 50)
    p = s.x[:, L.P]
    slack = 1e-12  # the ranges' edges recomputed here in another order of rounding
    assert np.all(np.abs(p - [0.0, -10.0, 0.0]) <= 1.0 + slack)
    assert np.all(np.abs(s.target[:, :3] - [100.0, 70.0, 50.0]) <= 50.0 + slack)
    np.testing.assert_allclose(np.linalg.norm(s.target[:, 3:], axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(s.x[:, L.Q_R], axis=1), 1.0)
    assert np.all(np.abs(s.x[:, L.W_R]) <= np.deg2rad(0.3) + slack)
    # the start true anomaly is spread over the orbit: all four quadrants (9 to 16 of the 50)
    nu = np.arctan2(*core.observation(s, PARAMS_RT)[:, [14, 13]].T)
    quadrants = np.floor(nu / (np.pi / 2)).astype(int) % 4
    assert np.all(np.bincount(quadrants, minlength=4) > 0), nu


@st.composite
def states(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    s = core.initial(rng, PARAMS_RT, 1)
    x = s.x.copy()
    x[0, L.P] = rng.uniform(-1500, 1500, 3)
    x[0, L.V] = rng.normal(0, 10.0 ** rng.uniform(-4, 1), 3)
    q = rng.normal(size=4)
    x[0, L.Q_R] = q / np.linalg.norm(q)
    x[0, L.W_R] = rng.normal(0, 10.0 ** rng.uniform(-4, 0.5), 3)
    return core.State(x, s.target, s.held, s.delta_v), rng.uniform(-1.5, 1.5, (1, 6))


@settings(max_examples=60, deadline=None)
@given(states())
def test_observation_in_bounds_and_sign_invariant(sa):
    s, a = sa
    lo, hi = core.observation_bounds(PARAMS_RT)
    res = core.step(s, a, PARAMS_RT)
    o = res.observation[0]
    assert np.all(np.isfinite(o)) and np.all(o >= lo) and np.all(o <= hi)
    assert np.isfinite(res.reward[0])
    flipped = s.x.copy()
    flipped[:, L.Q_R] *= -1.0
    tgt = s.target.copy()
    tgt[:, 3:] *= -1.0
    res2 = core.step(core.State(flipped, tgt, s.held, s.delta_v), a, PARAMS_RT)
    np.testing.assert_array_equal(res.observation, res2.observation)
    np.testing.assert_array_equal(res.record, res2.record)


def test_batched_start_rows_equal_single_draws():
    for overrides in ({}, {"task": {"randomize_target": True}, "leader_attitude": "rigid",
                           "leader_mode": "controlled"}):
        p = core.make_params(make_config(**overrides))
        batch = core.initial_from([np.random.default_rng(s) for s in range(40)], p)
        for s in range(40):
            one = core.initial(np.random.default_rng(s), p, 1)
            for a, b in zip(batch, one):
                np.testing.assert_array_equal(a[s], b[0])


def test_step_into_equals_step_bit_for_bit():
    # the buffered step (the single env's path) against the allocating one, over a trajectory
    # that feeds each buffered state back in (the state alternates between two buffers)
    n = 3
    s0 = core.initial(np.random.default_rng(4), PARAMS_RT, n)
    actions = np.random.default_rng(5).uniform(-1.2, 1.2, (12, n, 6))
    buffers = core.StepBuffers(n, PARAMS_RT.obs_dim)
    ref, buf = s0, s0
    held_obs = []
    for k, a in enumerate(actions):
        if k % 2:  # float32 actions (read as they are): the float64 of the same values
            a = a.astype(np.float32)
        r = core.step(ref, a.astype(np.float64), PARAMS_RT)
        b = core.step_into(buf, a, PARAMS_RT, buffers)
        for f in ("observation", "reward", "terms", "terminated", "reason", "is_success",
                  "record", "action"):
            np.testing.assert_array_equal(getattr(b, f), getattr(r, f), err_msg=f)
        for fb, fr in zip(b.state, r.state):
            np.testing.assert_array_equal(fb, fr)
        held_obs.append((b.observation.copy(), r.observation))
        ref, buf = r.state, b.state
    assert not np.array_equal(held_obs[0][0], held_obs[-1][0])
    for copied, fresh in held_obs:  # copies taken out are never written again
        np.testing.assert_array_equal(copied, fresh)
    clone = pickle.loads(pickle.dumps(buffers))  # fresh buffers, the same results
    np.testing.assert_array_equal(core.step_into(buf, actions[0], PARAMS_RT, clone).record,
                                  core.step(ref, actions[0], PARAMS_RT).record)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.sampled_from([1.0, 2.0, 3.0]))
def test_action_map_and_its_inverse_round_trip(action, k):
    """The one owner of the action map (core.input_of_action / action_of_input, Plant's
    input_of / action_of): the inverse undoes it, and the forward map is the compiled step's."""
    env_cfg = make_config(actuators={"action_exponent": k})
    params = core.make_params(env_cfg)
    a = np.asarray(action)
    u = core.input_of_action(a, params.action_scale, k)
    np.testing.assert_allclose(core.action_of_input(u, params.action_scale, k), a, atol=1e-12)
    assert np.all(np.abs(u) <= params.action_scale * (1 + 1e-12))
    clipped, applied = np.empty((1, 6)), np.empty((1, 6))
    assert not core._prepare_action(a.reshape(1, 6), params.action_scale, k, clipped, applied)
    np.testing.assert_allclose(applied[0], u, rtol=1e-15, atol=0.0)
    # saturated inputs map to the action limits
    sign = np.where(a >= 0.0, 1.0, -1.0)
    big = core.action_of_input(10.0 * params.action_scale * sign, params.action_scale, k)
    np.testing.assert_array_equal(big, sign)
