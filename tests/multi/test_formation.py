"""The multi-follower batch (formation_env.multi.formation, numpy only): shared leader,
geometries, coupling terms against direct computations."""

import numpy as np
import pytest

from formation_env import core
from formation_env.config import make_config
from formation_env.dynamics import layout as L
from formation_env.envs.spec import generator
from formation_env.multi import formation as F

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
