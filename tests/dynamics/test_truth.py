"""Tests of the independent inertial truth (tests/dynamics/truth.py) itself.

The truth is only worth something if it is right on its own terms, so it is checked here against
conserved quantities and exact solutions, not against the library:

* frames and quaternions: round trips, DCM products, the relative-state maps;
* cancellation-free differential gravity against 40-digit decimal arithmetic;
* J2: the energy integral v^2/2 - mu/r + Phi_J2 over an orbit (and Phi_J2 = -grad of a_J2);
* two body: the state and the relative state return after one period;
* torque-free rigid bodies: kinetic energy, inertial angular momentum, |q| = 1;
* drag: energy decreases monotonically and by exactly the drag work; a "controlled" leader keeps
  its Kepler energy;
* the relative velocity is the time derivative of the LVLH position (incl. the frame's roll rate);
* self-consistency over 2000 s on the e = 0.2 scenario, all perturbations on, rtol 1e-12 vs 1e-13.
"""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest

try:  # works whether or not tests/ is a package
    from tests.dynamics import truth as T
except ImportError:  # pragma: no cover - depends on the rootdir / import mode
    import truth as T

from formation_env.constants import J2_EARTH, MU_EARTH, R_EARTH

J_SC = np.diag([0.06, 0.06, 0.003])  # the library test's spacecraft [kg m^2]
M_SC = 100.0  # [kg]
RP = 6621e3  # perigee radius of the e = 0.2 scenario [m]
ECC = 0.2
A_SCEN = RP / (1.0 - ECC)


def _unit(q):
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q)


def _common(**kw):
    """Keyword arguments for propagate_truth with benign defaults (no torques, no drag)."""
    base = {
        "leader_q0": [1.0, 0.0, 0.0, 0.0], "leader_w0": [0.0, 0.0, 0.0],
        "follower_q0": [1.0, 0.0, 0.0, 0.0], "follower_w0": [0.0, 0.0, 0.0],
        "m_l": M_SC, "m_f": M_SC, "J_l": J_SC, "J_f": J_SC,
        "j2": False, "drag": False, "gravity_gradient": False,
    }
    base.update(kw)
    return base


# ------------------------------------------------------------------------------------------------
# algebra
# ------------------------------------------------------------------------------------------------
def test_quaternion_dcm_conventions():
    rng = np.random.default_rng(1)
    th = 0.7
    Rz = T.quat_to_dcm([math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)])
    # q_ab for b rotated by +th about z: b's x axis has a-coordinates (cos th, sin th, 0)
    np.testing.assert_allclose(Rz[:, 0], [math.cos(th), math.sin(th), 0.0], atol=1e-15)
    for _ in range(20):
        p, q = _unit(rng.normal(size=4)), _unit(rng.normal(size=4))
        R = T.quat_to_dcm(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(T._dcm_single(q), R, atol=1e-15)
        np.testing.assert_allclose(T.quat_to_dcm(T.quat_mul(p, q)), T.quat_to_dcm(p) @ R,
                                   atol=1e-14)
        qq = T.dcm_to_quat(R)
        assert T.attitude_angle(qq, q) < 1e-7  # arccos-free angle: ~sqrt(eps) resolution at 0
        np.testing.assert_allclose(qq * np.sign(qq[0] * q[0]), q, atol=1e-14)
        np.testing.assert_allclose(T.quat_mul(T.quat_conj(q), q), [1, 0, 0, 0], atol=1e-15)


def test_lvlh_basis_and_maps_round_trip():
    rng = np.random.default_rng(2)
    lrv = T.kepler_to_rv(A_SCEN, ECC, math.radians(10.0), 0.3, 0.5, 1.1)
    energy = 0.5 * lrv[3:] @ lrv[3:] - MU_EARTH / np.linalg.norm(lrv[:3])
    assert energy == pytest.approx(-MU_EARTH / (2 * A_SCEN), rel=1e-14)
    assert np.linalg.norm(T.kepler_to_rv(A_SCEN, ECC, 0.1, 0.2, 0.3, 0.0)[:3]) == pytest.approx(RP)
    B = T.lvlh_basis(lrv[:3], lrv[3:])
    np.testing.assert_allclose(B.T @ B, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(B[:, 0], lrv[:3] / np.linalg.norm(lrv[:3]), atol=1e-16)
    assert np.dot(B[:, 1], lrv[3:]) > 0.0  # e_theta along the motion
    for mode in ("free", "controlled"):
        p, v = rng.normal(size=3) * 1e3, rng.normal(size=3)
        kw = {"leader_mode": mode, "m_l": M_SC}
        frv = T.inertial_from_relative(lrv, p, v, **kw)
        rel = T.relative_from_inertial(lrv, frv, **kw)
        np.testing.assert_allclose(rel["p"], p, rtol=0, atol=1e-8)
        np.testing.assert_allclose(rel["v"], v, rtol=0, atol=1e-11)
    # vectorised form agrees with the single-state form
    P, V = rng.normal(size=(5, 3)) * 100.0, rng.normal(size=(5, 3)) * 0.1
    L = np.tile(lrv, (5, 1))
    F = T.inertial_from_relative(L, P, V, m_l=M_SC)
    np.testing.assert_allclose(F[3], T.inertial_from_relative(lrv, P[3], V[3], m_l=M_SC))


def test_relative_attitude_definition():
    rng = np.random.default_rng(3)
    q_il, q_if = _unit(rng.normal(size=4)), _unit(rng.normal(size=4))
    w_l, w_f = rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01
    lrv = T.kepler_to_rv(7e6, 0.01, 0.5, 0.1, 0.2, 0.3)
    rel = T.relative_from_inertial(lrv, lrv + 1.0, q_il=q_il, w_l=w_l, q_if=q_if, w_f=w_f,
                                   j2=False, drag=False)
    R_r = T.quat_to_dcm(rel["q_r"])
    np.testing.assert_allclose(R_r, T.quat_to_dcm(q_il).T @ T.quat_to_dcm(q_if), atol=1e-14)
    # w_r: follower-relative-to-leader rate in follower axes = w_f - R^fb_lb w_l
    np.testing.assert_allclose(rel["w_r"], w_f - R_r.T @ w_l, atol=1e-16)


def test_differential_gravity_is_cancellation_free():
    getcontext().prec = 40
    rng = np.random.default_rng(4)
    r_l = T.kepler_to_rv(A_SCEN, ECC, 0.2, 0.3, 0.4, 0.5)[:3]
    for scale in (1e-3, 1.0, 1e2, 1e4, 1e5):
        dr = rng.normal(size=3) * scale
        rl = [Decimal(float(x)) for x in r_l]
        rf = [Decimal(float(x)) + Decimal(float(d)) for x, d in zip(r_l, dr)]
        nl = sum(x * x for x in rl).sqrt() ** 3
        nf = sum(x * x for x in rf).sqrt() ** 3
        mu = Decimal(MU_EARTH)
        exact = np.array([float(-mu * f / nf + mu * x / nl) for f, x in zip(rf, rl)])
        got = T.differential_central_gravity(r_l, dr)
        assert np.linalg.norm(got - exact) <= 1e-14 * np.linalg.norm(exact)


def test_j2_acceleration_is_minus_gradient_of_potential_term():
    r = np.array([4.1e6, -3.3e6, 4.4e6])

    def phi(x):  # Phi_J2 = (j2_energy - v^2/2 + mu/r) at v = 0
        return T.j2_energy(x, np.zeros(3)) + MU_EARTH / np.linalg.norm(x)

    # 4th-order central differences at h = 1 km: truncation ~(h/r)^4 and rounding (phi is formed
    # next to mu/r ~ 6e7 J/kg) ~eps mu/r / h, both ~5e-10 relative (measured; the 2nd-order
    # stencil at h = 10 m was rounding-bound at 5e-8, within 2x of the 1e-7 asked)
    h = 1000.0
    grad = np.array([(8.0 * (phi(r + h * e) - phi(r - h * e)) - phi(r + 2 * h * e)
                      + phi(r - 2 * h * e)) / (12.0 * h) for e in np.eye(3)])
    np.testing.assert_allclose(T.accel_j2(r), -grad, rtol=1e-7)
    # textbook magnitude check: at the equator a_J2 = -(3/2) mu J2 R^2 / r^4 radially
    r_eq = np.array([R_EARTH, 0.0, 0.0])
    np.testing.assert_allclose(T.accel_j2(r_eq), [-1.5 * MU_EARTH * J2_EARTH / R_EARTH**2, 0, 0])


def test_gravity_gradient_torque_textbook():
    J = np.diag([0.06, 0.05, 0.003])
    r = 7e6
    for axis in np.eye(3):  # along a principal axis: no torque
        assert np.linalg.norm(T.gravity_gradient_torque(axis * r, J)) < 1e-20
    # r in the body x-z plane at 45 deg: tau_y = 3 mu/r^3 (J_xx - J_zz) c_x c_z > 0, i.e. the
    # torque turns the body z axis (least inertia) towards the local vertical
    r_b = r * np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5)])
    tau = T.gravity_gradient_torque(r_b, J)
    np.testing.assert_allclose(tau, [0.0, 3 * MU_EARTH / r**3 * (0.06 - 0.003) * 0.5, 0.0],
                               rtol=1e-14, atol=1e-22)


# ------------------------------------------------------------------------------------------------
# integrals of motion
# ------------------------------------------------------------------------------------------------
def test_j2_energy_is_conserved_over_an_orbit():
    lrv = T.kepler_to_rv(A_SCEN, ECC, math.radians(50.0), 0.3, 0.9, 0.0)
    frv = T.inertial_from_relative(lrv, [500.0, -1000.0, 800.0], [0.1, -0.5, 0.3], j2=True,
                                   drag=False)
    t = np.linspace(0.0, T.kepler_period(A_SCEN), 301)
    out = T.propagate_truth(leader_rv0=lrv, follower_rv0=frv, t_eval=t, **_common(j2=True))
    for r, v in ((out["r_l"], out["v_l"]), (out["r_f"], out["v_f"])):
        E = T.j2_energy(r, v)
        assert np.max(np.abs(E - E[0])) < 1e-10 * abs(E[0])
        # and the integral is not trivially satisfied: the two-body energy does change
        kepler = 0.5 * np.sum(v * v, axis=1) - MU_EARTH / np.linalg.norm(r, axis=1)
        assert np.max(np.abs(kepler - kepler[0])) > 1e4 * 1e-10 * abs(E[0])
        # J2 keeps the polar component of the angular momentum
        hz = np.cross(r, v)[:, 2]
        assert np.max(np.abs(hz - hz[0])) < 1e-10 * abs(hz[0])


def test_two_body_state_returns_after_one_period():
    el = (A_SCEN, ECC, math.radians(10.0), 0.3, 0.5)
    lrv = T.kepler_to_rv(*el, 0.0)
    frv = T.kepler_to_rv(*el, 2e-4)  # same orbit, ~1.3 km ahead: same period
    period = T.kepler_period(A_SCEN)
    t = np.linspace(0.0, period, 41)
    out = T.propagate_truth(leader_rv0=lrv, follower_rv0=frv, t_eval=t, **_common())
    # measured 2.9e-4 m and 2.7e-7 m/s (DOP853 at rtol 1e-12 on the 8300 km orbit)
    assert np.linalg.norm(out["r_l"][-1] - lrv[:3]) < 3e-3
    assert np.linalg.norm(out["v_l"][-1] - lrv[3:]) < 3e-6
    assert np.linalg.norm(out["r_f"][-1] - frv[:3]) < 3e-3
    assert np.linalg.norm(out["p"][-1] - out["p"][0]) < 1e-6
    assert np.linalg.norm(out["v"][-1] - out["v"][0]) < 1e-9
    # and it did go somewhere (the relative position varies strongly on an e = 0.2 orbit)
    assert np.ptp(out["p"][:, 0]) > 100.0


def test_torque_free_rigid_body():
    rng = np.random.default_rng(5)
    J_l = np.diag([0.06, 0.05, 0.003])
    A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    J_f = A @ np.diag([0.07, 0.04, 0.01]) @ A.T  # non-diagonal inertia
    w_l0 = np.array([0.02, 0.1, 0.01])  # near the intermediate axis: a tumbling body
    w_f0 = np.array([-0.05, 0.03, 0.08])
    lrv = T.kepler_to_rv(7e6, 0.01, 0.5, 0.0, 0.0, 0.0)
    frv = lrv + np.array([100.0, 0, 0, 0, 0.1, 0])
    t = np.linspace(0.0, 2000.0, 401)
    out = T.propagate_truth(
        leader_rv0=lrv, follower_rv0=frv, t_eval=t,
        **_common(leader_q0=_unit([0.3, 0.1, -0.5, 0.8]), leader_w0=w_l0,
                  follower_q0=_unit([0.9, -0.2, 0.1, 0.3]), follower_w0=w_f0, J_l=J_l, J_f=J_f,
                  leader_attitude="rigid"),
    )
    assert np.ptp(out["w_l"][:, 1]) > 0.05  # it does tumble
    for q, w, J in ((out["q_il"], out["w_l"], J_l), (out["q_if"], out["w_f"], J_f)):
        Tk = 0.5 * np.einsum("ni,ij,nj->n", w, J, w)
        H = np.einsum("nij,nj->ni", T.quat_to_dcm(q / np.linalg.norm(q, axis=1)[:, None]), w @ J)
        assert np.max(np.abs(Tk - Tk[0])) < 1e-10 * Tk[0]
        assert np.max(np.linalg.norm(H - H[0], axis=1)) < 1e-10 * np.linalg.norm(H[0])
        assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1.0)) < 1e-11


@pytest.mark.parametrize("leader_mode", ["free", "controlled"])
def test_drag_removes_energy_monotonically(leader_mode):
    # 325 km circular, inside one density band ([300, 350) km) so the work integral is smooth
    lrv = T.kepler_to_rv(R_EARTH + 325e3, 0.0, math.radians(51.6), 0.2, 0.0, 0.0)
    kw = {"j2": True, "drag": True, "leader_mode": leader_mode, "m_l": M_SC}
    frv = T.inertial_from_relative(lrv, [0.0, -500.0, 0.0], [0.0, 0.0, 0.0], **kw)
    t = np.linspace(0.0, 3000.0, 301)
    out = T.propagate_truth(leader_rv0=lrv, follower_rv0=frv, t_eval=t, cd_area_f=3.0,
                            **_common(**kw))
    h = np.linalg.norm(out["r_f"], axis=1) - R_EARTH
    assert 300e3 < h.min() and h.max() < 350e3
    bodies = [("f", 3.0)] if leader_mode == "controlled" else [("f", 3.0), ("l", 2.2)]
    for who, cda in bodies:
        r, v = out["r_" + who], out["v_" + who]
        E = T.j2_energy(r, v)
        assert np.all(np.diff(E) < 0.0)
        # the energy lost is the drag work: integral of a_D . v (Simpson, 10 s spacing)
        power = np.sum(T.accel_drag(r, v, cda / M_SC) * v, axis=1)
        work = (t[1] - t[0]) / 3.0 * (power[0] + power[-1] + 4 * power[1:-1:2].sum()
                                       + 2 * power[2:-1:2].sum())
        assert E[-1] - E[0] == pytest.approx(work, rel=1e-6)
    if leader_mode == "controlled":  # the leader flies two-body: Kepler energy and h constant
        r, v = out["r_l"], out["v_l"]
        E = 0.5 * np.sum(v * v, axis=1) - MU_EARTH / np.linalg.norm(r, axis=1)
        assert np.max(np.abs(E - E[0])) < 1e-11 * abs(E[0])
        hv = np.cross(r, v)
        assert np.max(np.linalg.norm(hv - hv[0], axis=1)) < 1e-11 * np.linalg.norm(hv[0])


# ------------------------------------------------------------------------------------------------
# relative state definitions
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("leader_mode", ["free", "controlled"])
def test_relative_velocity_is_time_derivative_of_p(leader_mode):
    lrv = T.kepler_to_rv(A_SCEN, ECC, math.radians(30.0), 0.3, 0.5, 0.0)
    kw = {"j2": True, "drag": True, "leader_mode": leader_mode, "m_l": M_SC}
    frv = T.inertial_from_relative(lrv, [0.0, 3000.0, 3000.0], [1.0, -2.0, 1.5], **kw)
    dt = 2.0
    t = np.arange(0.0, 400.0 + dt / 2, dt)
    out = T.propagate_truth(leader_rv0=lrv, follower_rv0=frv, t_eval=t, leader_attitude="lvlh",
                            **_common(**kw))
    p = out["p"]
    v_fd = (p[:-4] - 8 * p[1:-3] + 8 * p[3:-1] - p[4:]) / (12 * dt)  # 4th-order central
    v = out["v"][2:-2]
    # measured 1.2e-9 m/s (free) and 4.3e-9 m/s (controlled; 1.1e-9 with the stencils across a
    # density-band edge left out, which see the jump of the drag, ~1e-9 m/s^2 for a controlled
    # leader whose drag does not cancel the follower's): the stencil differences the truth's
    # dense output, good to ~rtol |p| ~ 3e-9 m, so it depends on where the steps fall. Asked:
    # 5e-8 m/s, far below the roll-rate term checked next (3.6e-3 m/s)
    assert np.max(np.abs(v - v_fd)) < 5e-8
    # the LVLH roll rate r a_h / h matters at this level (free leader only)
    lrv_t = np.hstack([out["r_l"], out["v_l"]])
    frv_t = np.hstack([out["r_f"], out["v_f"]])
    no_roll = T.relative_from_inertial(lrv_t, frv_t, leader_accel=np.zeros((len(t), 3)))["v"]
    roll_effect = np.max(np.abs(no_roll - out["v"]))
    if leader_mode == "free":
        assert roll_effect > 1e-4
    else:
        assert roll_effect < 1e-10  # rounding only: Omega has no roll component

    # "lvlh" leader attitude: body = LVLH, and w_l is the rate of that frame (in LVLH axes)
    np.testing.assert_allclose(T.quat_to_dcm(out["q_il"]), T.lvlh_basis(out["r_l"], out["v_l"]),
                               atol=1e-14)
    q = out["q_il"]
    q_dot = (q[:-4] - 8 * q[1:-3] + 8 * q[3:-1] - q[4:]) / (12 * dt)
    w_fd = 2.0 * T.quat_mul(T.quat_conj(q[2:-2]), q_dot)[:, 1:]
    assert np.max(np.abs(w_fd - out["w_l"][2:-2])) < 1e-12


def _smooth_density(h):
    """A single exponential (no band edges) [kg/m^3] for h [m]."""
    return 7.248e-11 * np.exp(-(np.asarray(h, dtype=float) - 250e3) / 45.546e3)


@pytest.mark.parametrize(("leader_mode", "density"),
                         [("free", _smooth_density), ("controlled", _smooth_density),
                          ("free", None), ("controlled", None)])
def test_offset_formulation_matches_plain_absolute_propagation(leader_mode, density):
    """The [r_l, v_l, dr, dv] state against the textbook [r_l, v_l, r_f, v_f] one.

    The plain form loses up to ~rtol |r| ~ 1e-6 m per step to differencing two absolute states.
    With the library's banded density both forms restart at every band-edge crossing of the
    spacecraft whose density matters, each body's density within a segment being its band's
    exponential (:func:`truth.solve_in_bands`); the smooth density gets the same restarts,
    harmlessly. Stepping blindly over the density jumps instead (with max_step = 5 s) cost the
    plain form 1.4e-4 m on AMD EPYC (and less on Intel: it depends on where the steps fall).
    Measured (AMD EPYC), max |dp| / |dv| over 2000 s, smooth and banded density:
    free 2.7e-8 / 1.8e-8 m, 2.3e-11 / 2.6e-11 m/s; controlled 1.5e-7 / 2.3e-7 m,
    1.5e-10 / 2.3e-10 m/s. Asked: 5e-6 m and 5e-9 m/s (>= 20x), far below the effects on p of
    J2 (1 m free, 2e4 m controlled) and of drag (8e-2 m free, 32 m controlled).
    """
    lrv = T.kepler_to_rv(A_SCEN, ECC, math.radians(10.0), 0.3, 0.5, 0.0)
    model = {"leader_mode": leader_mode, "j2": True, "drag": True, "m_l": M_SC,
             "density": density}
    frv = T.inertial_from_relative(lrv, [100.0, -200.0, 50.0], [0.05, -0.2, 0.1], **model)
    force = np.array([1e-3, -2e-3, 5e-4])
    t = np.linspace(0.0, 2000.0, 101)
    out = T.propagate_truth(leader_rv0=lrv, follower_rv0=frv, t_eval=t, force=force,
                            **_common(**model))
    assert out["n_segments"] > 10  # the perigee pass crosses density bands

    banded = T._BandedDensity(T._library_density if density is None else density)
    assert banded.enabled
    free = leader_mode == "free"
    band = [banded.band_of(np.linalg.norm(rv[:3]) - R_EARTH) for rv in (lrv, frv)]

    def rhs(_t, y):
        r_l, v_l, r_f, v_f = y[:3], y[3:6], y[6:9], y[9:]
        a_l = -MU_EARTH * r_l / np.linalg.norm(r_l) ** 3
        if free:
            a_l = a_l + T.accel_j2(r_l) + T.accel_drag(
                r_l, v_l, 2.2 / M_SC, lambda h: banded.rho(band[0], float(h[0])))
        a_f = (-MU_EARTH * r_f / np.linalg.norm(r_f) ** 3 + T.accel_j2(r_f)
               + T.accel_drag(r_f, v_f, 2.2 / M_SC, lambda h: banded.rho(band[1], float(h[0])))
               + T.lvlh_basis(r_l, v_l) @ force / M_SC)
        return np.concatenate([v_l, a_l, v_f, a_f])

    positions = [(lambda y: y[0:3]) if free else None, lambda y: y[6:9]]
    y, _, n_seg = T.solve_in_bands(rhs, t, np.concatenate([lrv, frv]), banded, band, positions,
                                   rtol=1e-13, atol=1e-9)
    assert n_seg == out["n_segments"]  # the same crossings, one segment each
    rel = T.relative_from_inertial(y[:, :6], y[:, 6:], **model)
    assert np.max(np.linalg.norm(rel["p"] - out["p"], axis=1)) < 5e-6
    assert np.max(np.linalg.norm(rel["v"] - out["v"], axis=1)) < 5e-9
    assert np.ptp(out["p"], axis=0).max() > 300.0


# ------------------------------------------------------------------------------------------------
# self-consistency of the truth on the library test's scenario
# ------------------------------------------------------------------------------------------------
def _scenario(leader_mode, leader_attitude, force_frame):
    lrv = T.kepler_to_rv(A_SCEN, ECC, math.radians(10.0), 0.3, 0.5, 0.0)
    model = {"leader_mode": leader_mode, "j2": True, "drag": True, "m_l": M_SC}
    frv = T.inertial_from_relative(lrv, [100.0, -200.0, 50.0], [0.05, -0.2, 0.1], **model)
    return {
        "leader_rv0": lrv, "follower_rv0": frv,
        "leader_q0": _unit([0.9, 0.2, -0.1, 0.3]), "leader_w0": [0.001, -0.002, 0.01],
        "follower_q0": _unit([0.9, 0.1, -0.2, 0.3]), "follower_w0": [0.002, 0.001, -0.02],
        "t_eval": np.linspace(0.0, 2000.0, 201), "m_l": M_SC, "m_f": M_SC,
        "J_l": J_SC, "J_f": J_SC, "leader_attitude": leader_attitude,
        "gravity_gradient": True, "drag_torque": True,
        "cp_l": (0.001, 0.0, 0.0), "cp_f": (0.0, 0.001, 0.002),
        "force": (1e-3, -2e-3, 5e-4), "force_frame": force_frame, "torque": (1e-7, 0.0, -2e-8),
        **{k: v for k, v in model.items() if k != "m_l"},
    }


@pytest.mark.parametrize(
    ("leader_mode", "leader_attitude", "force_frame"),
    [("free", "rigid", "lvlh"), ("controlled", "lvlh", "body")],
)
def test_truth_self_consistency_2000s(leader_mode, leader_attitude, force_frame):
    kw = _scenario(leader_mode, leader_attitude, force_frame)
    a = T.propagate_truth(rtol=1e-12, **kw)
    b = T.propagate_truth(rtol=1e-13, **kw)
    # the perigee pass crosses density bands, so the event/restart logic is exercised
    assert a["n_segments"] > 10
    assert np.max(np.linalg.norm(a["p"] - b["p"], axis=1)) < 1e-5
    assert np.max(np.linalg.norm(a["v"] - b["v"], axis=1)) < 1e-8
    assert np.max(T.attitude_angle(a["q_r"], b["q_r"])) < 1e-9
    assert np.max(np.linalg.norm(a["w_r"] - b["w_r"], axis=1)) < 1e-11
    # the scenario is not trivial: the formation moves by 100s of m, the attitude by radians
    assert np.ptp(a["p"], axis=0).max() > 300.0
    assert np.max(T.attitude_angle(a["q_r"][0], a["q_r"])) > 1.0
