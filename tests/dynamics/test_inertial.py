"""The inertial (ECI) representation, seed section 3.4, eq. (34)-(37), corrected (docs/model.md,
corrections 17-19).

Every property the seed claims is tested on random states and rates, the claims that fail are
asserted to fail, and the inertial equations are integrated and held to the LVLH model.
"""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.dynamics import inertial as I
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_T, rotvec_to_quat, skew
from formation_env.dynamics.integrators import solve_adaptive
from formation_env.dynamics.model import derivative_reference, leader_kinematics
from formation_env.dynamics.params import ModelParams, Perturbations
from formation_env.simulation import seed_scenario, simulate

from .conftest import ALL_MODES, full_params, random_states

seeds = st.integers(0, 2**32 - 1)
modes = st.sampled_from(ALL_MODES)
U_SCALE = np.array([0.5, 0.5, 0.5, 1e-4, 1e-4, 1e-4])


def _setup(seed, mode, n=4, w_scale=0.05):
    rng = np.random.default_rng(seed)
    X = random_states(rng, n, w_scale=w_scale)
    U = rng.normal(size=(n, 6)) * U_SCALE
    return rng, X, U, full_params(*mode).pack()


def _kin(X, prm):
    return leader_kinematics(X, np.broadcast_to(prm, (len(X), L.PARAM_SIZE)))


def _skew_part_max(A):
    return np.abs(A + np.swapaxes(A, -1, -2)).max()


# --- kinematics: J, J_dagger (34), the transport term (correction 18) -----------------------
@given(seeds, modes)
@settings(max_examples=25, deadline=None)
def test_J_dagger_is_the_left_pseudo_inverse(seed, mode):
    _, X, U, prm = _setup(seed, mode)
    t = I.inertial_matrices(X, U, prm)
    np.testing.assert_allclose(t["Jd"] @ t["J"], np.broadcast_to(np.eye(6), (4, 6, 6)), atol=1e-14)
    np.testing.assert_allclose(t["Jd"], np.linalg.pinv(t["J"]), atol=1e-13)
    J = t["J"]
    JtJ_inv_Jt = np.linalg.solve(np.swapaxes(J, 1, 2) @ J, np.swapaxes(J, 1, 2))
    np.testing.assert_allclose(t["Jd"], JtJ_inv_Jt, atol=1e-13)


def test_printed_J_dagger_is_not_a_left_inverse(rng):
    """Correction 19: the printed blkdiag(R^l_i, T^T) gives J_dagger J = blkdiag(I_3, I_3 / 4)."""
    X = random_states(rng, 3)
    R_il = _kin(X, full_params().pack())["R_il"]
    q = X[:, L.Q_R]
    product = I.kinematic_pinv(R_il, q, printed=True) @ I.kinematic_matrix(R_il, q)
    expected = np.diag([1.0, 1.0, 1.0, 0.25, 0.25, 0.25])
    np.testing.assert_allclose(product, np.broadcast_to(expected, (3, 6, 6)), atol=1e-14)
    assert np.abs(product - np.eye(6)).max() == pytest.approx(0.75)


def test_round_trip_lvlh_inertial(rng):
    for mode in ALL_MODES:
        prm = full_params(*mode).pack()
        X = random_states(rng, 5, w_scale=0.05)
        z = I.to_inertial(X, prm)
        np.testing.assert_allclose(I.from_inertial(z, prm), X, rtol=1e-13, atol=1e-12)
        # gamma_dot has no component along the null vector [0; q] (d/dt |q|^2 = 0)
        assert np.abs(np.sum(z[:, I.GAMMA][:, 3:] * z[:, I.GAMMA_DOT][:, 3:], -1)).max() < 1e-15


H = 0.01  # s, finite-difference step
STENCIL = np.array([-2.0, -1.0, 0.0, 1.0, 2.0]) * H


def _fd(f):
    """Fourth-order central difference at the middle of the five STENCIL samples f[0..4]."""
    return (f[0] - 8.0 * f[1] + 8.0 * f[3] - f[4]) / (12.0 * H)


def _trajectory(x0, prm, times, u=None):
    """LVLH states at ``times`` from the compiled kernel (tight adaptive integration)."""
    u = np.zeros(6) if u is None else u
    sol = solve_adaptive(x0, u, prm, (times[0], times[-1]), t_eval=times, rtol=1e-13)
    assert sol.success
    return sol.y.T


@pytest.mark.parametrize("mode", [("controlled", "lvlh", "lvlh"), ("free", "rigid", "body")])
def test_gamma_dot_is_the_rate_of_gamma_with_the_transport_term(rng, mode):
    """p^i_dot = R^i_l (v + w x p): the finite difference of gamma along a kernel trajectory
    matches J x2_i; the seed's R^i_l v (correction 18) is off by R^i_l (w x p)."""
    prm = full_params(*mode).pack()
    x0 = random_states(rng, 1, p_scale=300.0, w_scale=0.05)[0]
    Xs = _trajectory(x0, prm, 50.0 + STENCIL)
    z = I.to_inertial(Xs, prm)
    fd = _fd(z[:, I.GAMMA])
    np.testing.assert_allclose(z[2, I.GAMMA_DOT], fd, rtol=1e-8, atol=1e-11)
    R_il = _kin(Xs[2:3], prm)["R_il"][0]
    seed_pdot = R_il @ Xs[2, L.V]
    transport = R_il @ I.transport(Xs[2:3], prm)[0, :3]
    assert np.linalg.norm(fd[:3] - seed_pdot) > 1e3 * np.linalg.norm(fd[:3] - z[2, 20:23])
    np.testing.assert_allclose(fd[:3] - seed_pdot, transport, rtol=1e-6)


@pytest.mark.parametrize("mode", [("controlled", "lvlh", "lvlh"), ("free", "rigid", "body")])
def test_J_dagger_dot_matches_finite_difference(rng, mode):
    prm = full_params(*mode).pack()
    x0 = random_states(rng, 1, w_scale=0.05)[0]
    Xs = _trajectory(x0, prm, 50.0 + STENCIL)
    t = I.inertial_matrices(Xs, np.zeros(6), prm)
    fd = _fd(t["Jd"])
    np.testing.assert_allclose(t["Jd_dot"][2], fd, rtol=0, atol=1e-8 * np.abs(fd).max())
    fdJ = _fd(t["J"])
    np.testing.assert_allclose(t["J_dot"][2], fdJ, rtol=0, atol=1e-8 * np.abs(fdJ).max())


# --- the change of variables and the matrices -----------------------------------------------
@given(seeds, modes)
@settings(max_examples=25, deadline=None)
def test_inertial_velocity_form_of_the_lvlh_matrices(seed, mode):
    """C_i = C - M K is blkdiag(m_f S(w), Cr), skew; D_i = blkdiag(m_f mu / r_f^3 I, 0)."""
    _, X, U, prm = _setup(seed, mode)
    t = I.inertial_matrices(X, U, prm)
    sm, kin = t["lvlh"], t["lvlh"]["kin"]
    m_f, mu = prm[L.M_F], prm[L.MU]
    C_i, D_i = t["C_i"], t["D_i"]
    np.testing.assert_allclose(C_i[:, :3, :3], m_f * skew(kin["w"]), rtol=1e-14, atol=1e-18)
    np.testing.assert_array_equal(C_i[:, 3:, 3:], sm["Cr"])
    assert _skew_part_max(C_i) <= 1e-15 * np.abs(C_i).max()
    rho = X[:, L.P] + np.stack([kin["r"], 0 * kin["r"], 0 * kin["r"]], -1)
    k = m_f * mu / np.linalg.norm(rho, axis=-1) ** 3
    expected = np.zeros_like(D_i)
    expected[:, :3, :3] = k[:, None, None] * np.eye(3)
    np.testing.assert_allclose(D_i, expected, rtol=0, atol=1e-12 * k.max())


@given(seeds, modes)
@settings(max_examples=25, deadline=None)
def test_D_gamma_gamma_is_J_dagger_T_D_p(seed, mode):
    """Correction 17: D_g gamma = J_dagger^T D_i [p; 0] (J_dagger gamma = [p; 0], T^T q = 0)."""
    _, X, U, prm = _setup(seed, mode)
    t = I.inertial_matrices(X, U, prm)
    P0 = np.concatenate([X[:, L.P], np.zeros((4, 3))], -1)
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", t["Jd"], t["gamma"]), P0, rtol=1e-14, atol=1e-13
    )
    lhs = np.einsum("nij,nj->ni", t["D_g"], t["gamma"])
    rhs = np.einsum("nji,nj->ni", t["Jd"], np.einsum("nij,nj->ni", t["D_i"], P0))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12 * np.abs(rhs).max())


@given(seeds, modes)
@settings(max_examples=30, deadline=None)
def test_M_gamma_symmetric_positive_semidefinite_null_q(seed, mode):
    """M_g = M_g^T >= 0 with null space span([0; q]): y^T M_g y > 0 for y not along [0; q]."""
    rng, X, U, prm = _setup(seed, mode)
    M_g = I.inertial_matrices(X, U, prm)["M_g"]
    scale = np.abs(M_g).max()
    np.testing.assert_allclose(M_g, np.swapaxes(M_g, 1, 2), rtol=0, atol=1e-15 * scale)
    null = np.concatenate([np.zeros((4, 3)), X[:, L.Q_R]], -1)
    assert np.abs(np.einsum("nij,nj->ni", M_g, null)).max() < 1e-15 * scale
    # eigenvalues exactly {0, 4 eig(J_f), m_f, m_f, m_f}
    Jf = prm[L.J_F].reshape(3, 3)
    expected = np.sort(np.r_[0.0, 4.0 * np.linalg.eigvalsh(Jf), [prm[L.M_F]] * 3])
    eig = np.linalg.eigvalsh(M_g)
    np.testing.assert_allclose(eig, np.broadcast_to(expected, eig.shape), rtol=1e-12, atol=1e-12)
    # y^T M_g y > 0 off the null direction
    y = rng.normal(size=(4, 7))
    y -= np.sum(y * null, -1, keepdims=True) * null
    quad = np.einsum("ni,nij,nj->n", y, M_g, y)
    assert np.all(quad > 0.9 * 4 * np.linalg.eigvalsh(Jf).min() * np.sum(y**2, -1))


@given(seeds, modes)
@settings(max_examples=30, deadline=None)
def test_M_gamma_dot_equals_C_gamma_plus_transpose_and_37(seed, mode):
    """M_g_dot = J_dagger_dot^T M J_dagger + J_dagger^T M J_dagger_dot = C_g + C_g^T, and
    (37): M_g_dot - 2 C_g is skew-symmetric, so s^T (M_g_dot - 2 C_g) s = 0."""
    rng, X, U, prm = _setup(seed, mode)
    t = I.inertial_matrices(X, U, prm)
    M_g_dot, C_g = t["M_g_dot"], t["C_g"]
    scale = np.abs(C_g).max()
    np.testing.assert_allclose(M_g_dot, C_g + np.swapaxes(C_g, 1, 2), rtol=0, atol=1e-14 * scale)
    N = M_g_dot - 2.0 * C_g
    assert _skew_part_max(N) <= 5e-14 * scale  # measured <= 0.28e-14 * scale
    s = rng.normal(size=(4, 7)) * rng.uniform(0.1, 10.0, size=(4, 1))
    work = np.einsum("ni,nij,nj->n", s, N, s)
    assert np.all(np.abs(work) <= 1e-13 * np.abs(N).max() * np.sum(s**2, -1))


def test_C_gamma_is_not_skew_symmetric(rng):
    """The seed's own remark (C_g != -C_g^T although C = -C^T): true whenever q_dot != 0."""
    for mode in ALL_MODES:
        X = random_states(rng, 4, w_scale=0.05)
        C_g = I.inertial_matrices(X, np.zeros(6), full_params(*mode).pack())["C_g"]
        sym = np.abs(C_g + np.swapaxes(C_g, 1, 2)).max(axis=(1, 2))
        assert np.all(sym > 1e-2 * np.abs(C_g).max(axis=(1, 2))), mode


@pytest.mark.parametrize("mode", [("controlled", "lvlh", "lvlh"), ("free", "rigid", "body")])
def test_M_gamma_dot_matches_finite_difference_along_a_trajectory(rng, mode):
    """M_g_dot against a central difference of M_g at neighbouring times of a kernel run."""
    prm = full_params(*mode).pack()
    x0 = random_states(rng, 1, w_scale=0.05)[0]
    Xs = _trajectory(x0, prm, np.r_[0.0, 100.0 + STENCIL])[1:]
    t = I.inertial_matrices(Xs, np.zeros(6), prm)
    fd = _fd(t["M_g"])
    assert np.abs(fd).max() > 1e-4  # the attitude block does change
    np.testing.assert_allclose(t["M_g_dot"][2], fd, rtol=0, atol=1e-8 * np.abs(fd).max())
    C_g = t["C_g"][2]
    np.testing.assert_allclose(C_g + C_g.T, fd, rtol=0, atol=1e-8 * np.abs(fd).max())


# --- the dynamic equation --------------------------------------------------------------------
@pytest.mark.parametrize(("leader_mode", "attitude", "force_frame"), ALL_MODES)
def test_inertial_equation_equals_lvlh_derivative(rng, leader_mode, attitude, force_frame):
    """gamma_ddot from M_g gamma_ddot + C_g gamma_dot + D_g gamma + n_g = J_dagger^T (U + W)
    equals d/dt (J x2_i) = J_dot x2_i + J x2_i_dot from the LVLH model's derivative."""
    prm = full_params(leader_mode, attitude, force_frame).pack()
    X = random_states(rng, 8, w_scale=0.05)
    U = rng.normal(size=(8, 6)) * U_SCALE
    z = I.to_inertial(X, prm)
    terms = {}
    gdd = I.gamma_ddot(z, U, prm, terms=terms)
    dx = derivative_reference(X, U, prm)
    kin = terms["lvlh"]["kin"]
    x2 = np.concatenate([X[:, L.V], X[:, L.W_R]], -1)
    x2_dot = np.concatenate([dx[:, L.V], dx[:, L.W_R]], -1)
    x2_i_dot = x2_dot.copy()
    x2_i_dot[:, :3] += np.cross(kin["w_dot"], X[:, L.P]) + np.cross(kin["w"], x2[:, :3])
    ref = np.einsum("nij,nj->ni", terms["J_dot"], terms["x2_i"]) + np.einsum(
        "nij,nj->ni", terms["J"], x2_i_dot
    )
    err = np.abs(gdd - ref).max(axis=0) / np.abs(ref).max(axis=0)
    assert np.all(err < 1e-12), err
    # the solve satisfies the seed's equation and the unit-norm constraint
    rhs = (
        terms["U_g"]
        + terms["W_g"]
        - np.einsum("nij,nj->ni", terms["C_g"], z[:, I.GAMMA_DOT])
        - np.einsum("nij,nj->ni", terms["D_g"], z[:, I.GAMMA])
        - terms["n_g"]
    )
    resid = np.einsum("nij,nj->ni", terms["M_g"], gdd) - rhs
    assert np.abs(resid).max() < 1e-13 * np.abs(rhs).max()
    q, q_dot = z[:, I.GAMMA][:, 3:], z[:, I.GAMMA_DOT][:, 3:]
    np.testing.assert_allclose(np.sum(q * gdd[:, 3:], -1), -np.sum(q_dot**2, -1), atol=1e-18)


def test_inertial_translation_is_newtons_relative_two_body_equation(rng):
    """Unperturbed: m_f p^i_ddot = -m_f mu (r_f / |r_f|^3 - r_l / |r_l|^3) + R^i_l F."""
    prm = ModelParams(perturbations=Perturbations(False, False, False, False)).pack()
    X = random_states(rng, 6, p_scale=1e3)
    F = np.c_[rng.normal(size=(6, 3)), np.zeros((6, 3))]
    z = I.to_inertial(X, prm)
    gdd = I.gamma_ddot(z, F, prm)
    R_il = _kin(X, prm)["R_il"]
    r_l = X[:, L.R_L]
    r_f = r_l + z[:, I.GAMMA][:, :3]
    mu, m_f = prm[L.MU], prm[L.M_F]

    def g(r):
        return -mu * r / np.linalg.norm(r, axis=-1, keepdims=True) ** 3

    expected = g(r_f) - g(r_l) + np.einsum("nij,nj->ni", R_il, F[:, :3]) / m_f
    np.testing.assert_allclose(gdd[:, :3], expected, rtol=1e-8, atol=1e-15)


# --- simulation: the inertial representation reproduces the LVLH motion ---------------------
FORCE = np.array([2e-5, -1e-5, 3e-5])  # N (0.2 um/s^2 on 100 kg)
TORQUE = np.array([1e-8, -2e-8, 5e-9])  # N m (sized for J = diag(0.06, 0.06, 0.003))
PERIOD = 7493.0  # s, the seed orbit (docs/model.md, correction 20)


def _compare(cases, t, force, torque, rtol):
    """Integrate each (params, x0) in both representations; return per-case max errors."""
    prms = np.array([params.pack() for params, _ in cases])
    X0 = np.array([x0 for _, x0 in cases])
    _, Z = I.solve_inertial(X0, np.r_[force, torque], prms, (t[0], t[-1]), t_eval=t, rtol=rtol)
    out = []
    for k, (params, x0) in enumerate(cases):
        lvlh = simulate(params, x0, t, force=force, torque=torque, method="adaptive").states
        back = I.from_inertial(Z[:, k], prms[k])
        z_lvlh = I.to_inertial(lvlh, prms[k])
        out.append(
            {
                "p": np.abs(back[:, L.P] - lvlh[:, L.P]).max(),
                "p_scale": np.abs(lvlh[:, L.P]).max(),
                "v": np.abs(back[:, L.V] - lvlh[:, L.V]).max(),
                "q": np.abs(back[:, L.Q_R] - lvlh[:, L.Q_R]).max(),
                "w": np.abs(back[:, L.W_R] - lvlh[:, L.W_R]).max(),
                "gamma_dot": np.abs(Z[:, k, I.GAMMA_DOT] - z_lvlh[:, I.GAMMA_DOT]).max(),
                "q_norm": np.abs(np.linalg.norm(Z[:, k, 16:20], axis=-1) - 1.0).max(),
            }
        )
    return out


def _tumbling(leader_mode, w_r=(0.01, -0.02, 0.015), **kw):
    params, x0 = seed_scenario(leader_mode, **kw)
    x0 = x0.copy()
    x0[L.Q_R] = rotvec_to_quat([0.3, -0.2, 0.5])
    x0[L.W_R] = w_r
    return params, x0


def test_inertial_simulation_agrees_with_lvlh_over_an_orbit():
    """Seed scenarios (controlled and free leader), tumbling follower, constant force and
    torque, one orbit: gamma, gamma_dot integrated from the inertial equations (rtol 1e-10)
    against the LVLH kernel (simulate, adaptive, rtol 1e-11), both restarting at density-band
    edges. Measured: |dp| 3.2e-8 m on a 162 km excursion (controlled: the follower feels full
    J2, correction 22) and 1.3e-8 m on 34 m (free); |dq| 1.3e-6; |dw_r| 6.1e-8 rad/s. (Stepping
    across the band edges instead, both integrators: 5.8e-4 m and 6.5e-5 m.)"""
    t = np.linspace(0.0, PERIOD, 41)
    errs = _compare([_tumbling("controlled"), _tumbling("free")], t, FORCE, TORQUE, rtol=1e-10)
    for e in errs:
        assert e["p"] < 1e-4 + 2e-7 * e["p_scale"], e
        assert e["v"] < 1e-5, e
        assert e["q"] < 1e-5, e
        assert e["w"] < 1e-6, e
        assert e["q_norm"] < 1e-6, e
    assert errs[0]["p_scale"] > 1e5 and errs[1]["p_scale"] < 1e2  # the two regimes were covered


@pytest.mark.slow
def test_inertial_simulation_agrees_with_lvlh_with_j3_slow():
    """The one-orbit comparison above with J3 on as well (both spacecraft for the free leader).
    Measured (~50 s): |dp| 9.6e-9 m (162 km) and 2.2e-8 m (34 m), |dq| 1.7e-6, |dw_r| 7.8e-8."""
    t = np.linspace(0.0, PERIOD, 41)
    cases = []
    for leader_mode in ("controlled", "free"):
        params, x0 = _tumbling(leader_mode)
        cases.append((replace(params, perturbations=replace(params.perturbations, j3=True)), x0))
    for e in _compare(cases, t, FORCE, TORQUE, rtol=1e-10):
        assert e["p"] < 1e-4 + 2e-7 * e["p_scale"], e
        assert e["v"] < 1e-5, e
        assert e["q"] < 1e-5, e
        assert e["w"] < 1e-6, e


@pytest.mark.slow
def test_inertial_simulation_agrees_with_lvlh_all_perturbations_slow():
    """All perturbations but the drag torque, rigid (tumbling) leader, body-axes force, faster
    follower tumble. (With full_params' drag torque, 1-2 cm centre-of-pressure offsets on these
    CubeSat inertias spin both bodies up to ~0.2 rad/s and the attitude is not reproducible
    even by the LVLH integrator alone: rtol 1e-10..1e-12 all differ from 1e-13 by ~4e-2 in q.)"""
    t = np.linspace(0.0, PERIOD, 41)
    cases = []
    for leader_mode in ("controlled", "free"):
        _, x0 = _tumbling(leader_mode, w_r=(0.05, -0.03, 0.1))
        base = full_params(leader_mode, "rigid", "body", drag_torque=False)
        x0[L.W_L] = [1e-3, -2e-3, 5e-3]
        cases.append((base, x0))
    errs = _compare(cases, t, FORCE, TORQUE, rtol=1e-11)
    # measured (~220 s): |dp| 1.4e-7 m (162 km) and 1.3e-7 m (423 m), |dq| 5.6e-6, |dw_r| 6.1e-7
    # (2.0e-5 m and 5.8e-6 m before both integrators restarted at density-band edges); with
    # full_params' follower inertia zz 0.012 kg m^2 (AMD EPYC, ~500 s on a shared core):
    # 1.1e-7 m (162 km and 417 m), |dq| 6.0e-6, |dw_r| 5.1e-7
    for e in errs:
        assert e["p"] < 1e-4 + 2e-7 * e["p_scale"], e
        assert e["q"] < 5e-5, e
        assert e["w"] < 5e-6, e


def test_T_identities_used(rng):
    """T(q)^T T(q) = I/4 and T(q)^T q = 0 for unit q: what makes 4 T^T the left inverse and
    J_dagger gamma = [p; 0]."""
    q = random_states(rng, 5)[:, L.Q_R]
    T = quat_T(q)
    np.testing.assert_allclose(
        np.swapaxes(T, 1, 2) @ T, np.broadcast_to(np.eye(3) / 4, (5, 3, 3)), atol=1e-16
    )
    assert np.abs(np.einsum("nji,nj->ni", T, q)).max() < 1e-16
