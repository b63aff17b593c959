"""The multi-follower batch (formation_env.multi.formation, numpy only): shared leader,
geometries, coupling terms against direct computations."""

import numpy as np
import pytest

from formation_env import core
from formation_env.config import make_config
from formation_env.dynamics import layout as L
from formation_env.envs.spec import generator
from formation_env.multi import formation as F
from formation_env.multi.batch import make_batch

STEPS = 300


@pytest.fixture(scope="module")
def params():
    return core.make_params(make_config("default"))


@pytest.mark.parametrize("name", sorted(F.FORMATIONS))
def test_leader_columns_stay_equal_bit_for_bit(params, name):
    geom = F.make_geometry(name)
    st = F.start_state(generator(3)[0], params, geom)
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        st = core.step(st, rng.uniform(-1, 1, (geom.n, 6)), params).state
    leader = st.x[:, F.LEADER]
    assert (leader == leader[0]).all()
    # the followers differ (the test would pass trivially for identical rows)
    assert np.ptp(st.x[:, L.P], axis=0).max() > 1.0


def test_start_state_poses(params):
    geom = F.crossing(3)
    st = F.start_state(generator(0)[0], params, geom)
    task = params.config.task
    dp = np.abs(st.x[:, L.P] - geom.start)
    assert (dp <= task.start_position_noise + 1e-9).all() and dp.max() > 0
    np.testing.assert_array_equal(st.target[:, :3], geom.target)
    np.testing.assert_array_equal(st.target[:, 3:], geom.target_q)
    # the crossing's straight paths all pass through the centre
    mid = 0.5 * (geom.start + geom.target)
    np.testing.assert_allclose(mid, np.broadcast_to(F.CENTRE, mid.shape), atol=1e-12)


def test_pair_distances_and_terms_against_loops():
    rng = np.random.default_rng(1)
    m, n, k = 2, 4, 2
    x = rng.normal(size=(m, n, L.STATE_SIZE)) * 5
    d = F.pair_distances(x[..., L.P])
    feats = F.neighbour_features(x, d, k, 10.0, 0.3, 10.0)
    sep = F.separation_term(d, 10.0, 1.0)
    for g in range(m):
        for i in range(n):
            dist = [np.linalg.norm(x[g, j, L.P] - x[g, i, L.P]) if j != i else np.inf
                    for j in range(n)]
            near = np.argsort(dist)[:k]
            want = np.concatenate([np.r_[(x[g, j, L.P] - x[g, i, L.P]) / 10.0,
                                         (x[g, j, L.V] - x[g, i, L.V]) / 0.3] for j in near])
            np.testing.assert_allclose(feats[g, i], np.clip(want, -10, 10), rtol=1e-6)
            want_sep = -sum(max(0.0, 1 - dj / 10.0) for dj in dist)
            assert sep[g, i] == pytest.approx(want_sep)


def test_terminal_penalty_matches_core(params):
    r = np.array([1.5, -0.5])
    c = params.coef
    want = (np.minimum(r, 0) - c[core.K.R_MAX]) / (1 - c[core.K.GAMMA])
    np.testing.assert_array_equal(F.terminal_penalty(r, c), want)
    assert (F.terminal_penalty(r, c) + r < -c[core.K.R_MAX]).all()  # ending never pays


@pytest.mark.parametrize(("formation", "n", "match"), [
    ("square", None, "formation must be one of"),
    ("tetrahedron", 3, "must be 4"),
    (5, None, "formation must be a name"),
    ({"start": [[0, -10, 0]]}, None, "missing \\['target'\\]"),
    ({"start": [[0, -10, 0]], "target": [[0, 1, 0], [0, 2, 0]]}, None, "shape \\(1, 3\\)"),
    ({"start": [[0, -10, np.nan]], "target": [[0, 1, 0]]}, None, "finite"),
    ("triangle", 0, "n_followers must be an int >= 1"),
])
def test_bad_geometry(formation, n, match):
    with pytest.raises((ValueError, TypeError), match=match):
        F.make_geometry(formation, n)


def test_check_separated():
    with pytest.raises(ValueError, match="followers 0 and 1 are 1 m apart"):
        F.check_separated(np.array([[0, 0, 0], [0, 1.0, 0]]), 2.0, "start")
    F.check_separated(np.array([[0, 0, 0], [0, 3.0, 0]]), 2.0, "start")


def test_avoidance_velocity_against_a_loop():
    rng = np.random.default_rng(2)
    p = rng.normal(size=(2, 4, 3)) * 8
    d = F.pair_distances(p)
    va = F.avoidance_velocity(p, d, 15.0, 0.2)
    for g in range(2):
        for i in range(4):
            want = np.zeros(3)
            for j in range(4):
                dij = np.linalg.norm(p[g, i] - p[g, j])
                if j != i and dij < 15.0:
                    u = (p[g, i] - p[g, j]) / dij
                    want += 0.2 * (1 - dij / 15.0) * (u + np.cross([1.0, 0, 0], u))
            np.testing.assert_allclose(va[g, i], want, atol=1e-15)


def test_guidance_error_gives_the_core_velocity_term(params):
    """The numpy guidance error, priced as the core prices it, is the core's velocity term."""
    geom = F.crossing(3)
    st = F.start_state(generator(0)[0], params, geom)
    rng = np.random.default_rng(0)
    for _ in range(30):
        res = core.step(st, rng.uniform(-1, 1, (3, 6)), params)
        st = res.state
        g = F.guidance_error(st.x, st.target[:, :3], params.coef)
        c = params.coef
        term = -c[core.K.W_VEL] * np.linalg.norm(g, axis=1) / c[core.K.S_VEL]
        np.testing.assert_allclose(term, res.terms[:, core.TERM_NAMES.index("velocity")],
                                   rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_the_roundabout_field_clears_the_crossing(n):
    """Flying the guidance command v_c + v_a exactly (kinematics, 1 s steps) from noisy
    crossing starts: every follower reaches its target and no two collide (come within the
    env's collision radius, 2 m; measured at least 8.4 m apart), while the command without v_a
    brings them together (within it; measured 0.5 m at most) at the centre."""
    geom, rng = F.crossing(n), np.random.default_rng(0)
    k_p, v_max = 0.04, 0.2
    radius = make_batch().coupling.collision_radius
    for avoid, check in ((0.2, lambda dmin, err: dmin > radius and err < 1e-3),
                         (0.0, lambda dmin, err: dmin < radius)):
        for _ in range(5):
            p = geom.start + rng.normal(0, 0.3, geom.start.shape)
            dmin = np.inf
            for _ in range(1500):
                e = p - geom.target
                en = np.linalg.norm(e, axis=1, keepdims=True)
                v = -np.minimum(k_p, v_max / np.maximum(en, 1e-12)) * e
                d = F.pair_distances(p[None])
                if avoid:
                    v = v + F.avoidance_velocity(p[None], d, 20.0, avoid)[0]
                p = p + v
                dmin = min(dmin, d.min())
            assert check(dmin, np.linalg.norm(p - geom.target, axis=1).max()), (avoid, dmin)
