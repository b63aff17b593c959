"""The J3 zonal harmonic (an option, off by default): the acceleration against hand computations
(the closed form at the pole and the equator, Vallado's component form, and a finite-difference
gradient of the J3 potential), its jerk, the kernel held equal to the matrix form, and the force
as the kernel applies it in both leader modes. The inertial truth comparison with J3 on is in
test_against_truth.py."""

import numpy as np
import pytest

from formation_env.config import EnvConfig, make_config
from formation_env.constants import MU_EARTH, R_EARTH
from formation_env.dynamics import layout as L
from formation_env.dynamics.integrators import derivative
from formation_env.dynamics.model import derivative_reference, j3_acceleration, j3_jerk
from formation_env.dynamics.params import ModelParams, Perturbations
from formation_env.dynamics.state import make_state

from . import truth
from .conftest import ALL_MODES, full_params, random_states

J3 = -2.53266e-6  # EGM-96: -C30 (unnormalised) = -sqrt(7) * 9.57254e-7
NONE = dict(j2=False, drag=False, gravity_gradient=False)
K = np.array([0.0, 0.0, 1.0])
POINTS = np.array([
    [7e6, 0.0, 0.0],  # equator
    [0.0, 0.0, 7e6],  # north pole
    [0.0, 0.0, -6.8e6],  # south pole
    [4.1e6, -3.3e6, 4.6e6],
    [-2.2e6, 5.9e6, -2.9e6],
    [6.0e6, 1.0e6, 2.5e6],
])


def _vallado(r):
    """Vallado's ECI components, written out once more: a_x = -(5 J3 mu R^3 / (2 r^7)) x
    (3 z - 7 z^3 / r^2), a_y likewise, a_z = -(5 J3 mu R^3 / (2 r^7)) (6 z^2 - 7 z^4 / r^2 -
    3 r^2 / 5)."""
    x, y, z = r
    rn = np.linalg.norm(r)
    c = -2.5 * J3 * MU_EARTH * R_EARTH**3 / rn**7
    g = 3.0 * z - 7.0 * z**3 / rn**2
    return np.array([c * x * g, c * y * g, c * (6.0 * z**2 - 7.0 * z**4 / rn**2 - 0.6 * rn**2)])


def _potential(r, jn, n):
    """The zonal term of the geopotential U = (mu / r) [1 - sum J_n (R / r)^n P_n(z / r)]
    (a = +grad U): -(mu / r) J_n (R / r)^n P_n(z / r), for n = 2, 3."""
    rn = np.linalg.norm(r)
    s = r[2] / rn
    P = {2: (3.0 * s**2 - 1.0) / 2.0, 3: (5.0 * s**3 - 3.0 * s) / 2.0}[n]
    return -(MU_EARTH / rn) * jn * (R_EARTH / rn) ** n * P


def _gradient(f, r, h=1.0):
    """Central differences, 1 m steps (relative truncation error ~ (h / r)^2 ~ 1e-14)."""
    return np.array([(f(r + h * e) - f(r - h * e)) / (2.0 * h) for e in np.eye(3)])


def test_off_by_default():
    assert not EnvConfig().scenario.perturbations.j3
    prm = ModelParams().pack()
    assert prm[L.USE_J3] == 0.0 and prm[L.J3] == J3 == ModelParams().j3 == truth.J3_EARTH
    on = make_config(perturbations={"j3": True}).scenario.model_params().pack()
    assert on[L.USE_J3] == 1.0


def test_closed_form_at_the_poles_and_the_equator():
    """P3(+-1) = +-1 and dP3/ds(0) = -3/2: over a pole a = 4 mu J3 R^3 / r^5 (+-z), radial; on
    the equator a = 3/2 mu J3 R^3 / r^5 along +z (J3 < 0: southward, the pear's stem)."""
    for r, a_hand in [(7e6, [0.0, 0.0, 4.0]), (-7e6, [0.0, 0.0, 4.0])]:
        a = j3_acceleration(np.array([0.0, 0.0, r]), K, MU_EARTH, J3, R_EARTH)
        np.testing.assert_allclose(a, np.array(a_hand) * MU_EARTH * J3 * R_EARTH**3 / 7e6**5,
                                   rtol=1e-14, atol=0.0)
    a = j3_acceleration(np.array([0.0, 7e6, 0.0]), K, MU_EARTH, J3, R_EARTH)
    np.testing.assert_allclose(a, [0.0, 0.0, 1.5 * MU_EARTH * J3 * R_EARTH**3 / 7e6**5],
                               rtol=1e-14, atol=1e-30)
    assert a[2] == pytest.approx(-2.3377e-5, rel=1e-4)  # m/s^2


@pytest.mark.parametrize("r", POINTS)
def test_acceleration_against_vallado_and_the_potential(r):
    a = j3_acceleration(r, K, MU_EARTH, J3, R_EARTH)
    np.testing.assert_allclose(a, _vallado(r), rtol=1e-13, atol=1e-20)
    np.testing.assert_allclose(a, truth.accel_j3(r), rtol=1e-13, atol=1e-20)
    fd = _gradient(lambda s: _potential(s, J3, 3), r)
    assert np.abs(a - fd).max() < 1e-8 * np.abs(a).max()
    # the same sign convention reproduces the package's J2 from its own potential
    from formation_env.dynamics.perturbations import j2_acceleration
    fd2 = _gradient(lambda s: _potential(s, 1.08262668e-3, 2), r)
    a2 = j2_acceleration(r, K, MU_EARTH, 1.08262668e-3, R_EARTH)
    assert np.abs(a2 - fd2).max() < 1e-8 * np.abs(a2).max()


def test_any_axes():
    """The pole as an argument: the same field in rotated axes (as the follower's is in LVLH)."""
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for r in POINTS:
        a_rot = j3_acceleration(Q @ r, Q @ K, MU_EARTH, J3, R_EARTH)
        np.testing.assert_allclose(a_rot, Q @ _vallado(r), rtol=1e-12, atol=1e-18)


def test_jerk_is_the_rate_of_the_acceleration(rng):
    X = random_states(rng, 6)
    r, v = X[:, L.R_L], X[:, L.V_L]
    # 4th-order stencil along the velocity, measured 3.1e-12 (rounding); the 2nd-order one at
    # h = 0.02 s was truncation-bound, ~(h |v| / r)^2: 2.3e-9, within 4.4x of the bound
    h = 0.1  # s

    def acc(s):
        return j3_acceleration(r + s * v, K, MU_EARTH, J3, R_EARTH)

    fd = (8.0 * (acc(h) - acc(-h)) - acc(2.0 * h) + acc(-2.0 * h)) / (12.0 * h)
    jerk = j3_jerk(r, v, K, MU_EARTH, J3, R_EARTH)
    assert np.abs(jerk - fd).max() < 1e-8 * np.abs(jerk).max()


def _dv(params, p):
    """Leader at (7000 km, 0, 0) moving along +y (LVLH = ECI axes), follower at p, at rest."""
    x = make_state([7e6, 0.0, 0.0], [0.0, 7.5e3, 0.0], p, [0.0, 0.0, 0.0])
    return derivative(x, np.zeros(6), params.pack())[0]


@pytest.mark.parametrize("p", [(0.0, 0.0, 0.0), (-3e5, 2e5, 1.5e6), (1e5, -4e5, -2.5e6)])
def test_controlled_leader_follower_feels_the_full_j3(p):
    off = ModelParams(leader_mode="controlled", perturbations=Perturbations(**NONE))
    on = ModelParams(leader_mode="controlled", perturbations=Perturbations(**NONE, j3=True))
    got = _dv(on, p)[L.V] - _dv(off, p)[L.V]
    rho = np.array([7e6, 0.0, 0.0]) + np.asarray(p)  # ECI = LVLH here
    np.testing.assert_allclose(got, _vallado(rho), rtol=1e-8, atol=1e-14)
    np.testing.assert_array_equal(_dv(on, p)[L.V_L], _dv(off, p)[L.V_L])  # Keplerian leader


def test_free_leader_feels_it_too():
    """At p = 0 the follower feels what the leader feels: no differential force."""
    off = _dv(ModelParams(perturbations=Perturbations(**NONE)), (0.0, 0.0, 0.0))
    on = _dv(ModelParams(perturbations=Perturbations(**NONE, j3=True)), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(on[L.V_L] - off[L.V_L], _vallado(np.array([7e6, 0.0, 0.0])),
                               rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(on[L.V] - off[L.V], 0.0, atol=1e-15)


@pytest.mark.parametrize(("leader_mode", "attitude", "force_frame"), ALL_MODES)
def test_kernel_equals_matrix_form_with_j3(rng, leader_mode, attitude, force_frame):
    # with J3 the only force perturbation as well (J3 is ~1e-3 of J2); no gravity-gradient
    # torque there: on the leader's symmetric inertia its z part is then zero up to rounding,
    # which a relative comparison cannot take
    for params in (full_params(leader_mode, attitude, force_frame, j3=True),
                   full_params(leader_mode, attitude, force_frame, j2=False, drag=False,
                               gravity_gradient=False, j3=True)):
        prm = params.pack()
        X = random_states(rng, 8)
        U = rng.normal(size=(8, 6)) * [0.1, 0.1, 0.1, 1e-4, 1e-4, 1e-4]
        fast = derivative(X, U, prm)
        ref = derivative_reference(X, U, prm)
        scale = np.abs(ref).max(axis=0) + 1e-30
        # rounding, measured <= 2.0e-12 (see test_srp's twin for why it is not ~1e-16)
        assert np.max(np.abs(fast - ref) / scale) < 5e-11


def test_the_env_core_integrates_j3_as_the_kernel_does():
    """core.step (its own compiled pass, which calls the kernel's RK4 rows) against the kernel's
    rk4_batch with J3 on. Numba caches core.py's compiled code keyed on core.py alone: a stale
    cache after a kernel change ignores J3 here and fails this test (delete __pycache__)."""
    from formation_env import core
    from formation_env.dynamics import kernel

    for mode in ("controlled", "free"):
        P = core.make_params(make_config(perturbations={"j3": True}, leader_mode=mode))
        s = core.initial(np.random.default_rng(4), P, 3)
        got = core.step(s, np.zeros((3, 6)), P).state.x
        want = np.empty_like(s.x)
        kernel.rk4_batch(s.x, np.zeros((3, 6)), P.model[None, :], P.dt, P.substeps, want)
        np.testing.assert_array_equal(got, want)
        off = core.make_params(make_config(perturbations={"j3": False}, leader_mode=mode))
        assert not np.array_equal(core.step(s, np.zeros((3, 6)), off).state.x, got)
