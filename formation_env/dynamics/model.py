"""The 6-DOF model in Euler-Lagrange form (seed eq. 19, 28, 30-31, with the corrections of
docs/model.md).

    x1 = [p; q_r],  x2 = [v; w_r],  x1_dot = Lambda(x1) x2,
    M x2_dot + C x2 + D [p; 0] + n = U + W.

This module is the readable reference: batched numpy, one matrix per state. The compiled kernel
(:mod:`formation_env.dynamics.kernel`) integrates the same equations and is tested equal to
:func:`derivative_reference`. All inputs are batch-first: states ``(n, 26)``, inputs ``(n, 6)``,
parameter vectors ``(n, PARAM_SIZE)`` (or one ``(PARAM_SIZE,)`` broadcast).

Translation (docs/model.md, correction 12 and "Perturbed leader"), LVLH components, with the
frame's angular velocity w = [r a_h,l / h, 0, h / r^2] and its rate w_dot (w = [0, 0, nu_dot]
for a Keplerian leader):

    Ct = 2 m_f S(w)                                    (skew-symmetric)
    Dt = m_f (S(w_dot) + S(w)^2 + mu / r_f^3 I)        (depends on p through r_f; not symmetric)
    nt = m_f mu [r_l / r_f^3 - 1 / r_l^2, 0, 0]
    Ft = F_a + m_f (a_f - a_l)                         (a_l = 0 for the controlled leader)

Rotation (docs/model.md, "Attitude and relative rotation"), follower body axes, b = R_r^T w_l:

    Cr = J_f S(b) + S(b) J_f - S(J_f (w_r + b))       (skew-symmetric)
    nr = S(b) J_f b + J_f R_r^T alpha_0                (alpha_0: the leader's angular acceleration
                                                        not caused by its torques)
    Ur = tau_f,a ;  Wr = tau_f,d - J_f R_r^T J_l^-1 tau_l,d
"""

from __future__ import annotations

import numpy as np

from formation_env.dynamics import layout as L
from formation_env.dynamics import perturbations as pert
from formation_env.dynamics.frames import (
    dcm_to_quat,
    lvlh_basis,
    quat_mul,
    quat_T,
    quat_to_dcm,
    skew,
)

_EZ = np.array([0.0, 0.0, 1.0])


def _mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


def _mT(A):
    return np.swapaxes(A, -1, -2)


def _broadcast(x, u, prm):
    x = np.atleast_2d(np.asarray(x, dtype=float))
    n = x.shape[0]
    u = np.broadcast_to(np.asarray(u, dtype=float), (n, 6))
    prm = np.broadcast_to(np.asarray(prm, dtype=float), (n, L.PARAM_SIZE))
    return x, u, prm


def j3_acceleration(r, pole, mu, j3, r_e):
    """J3 acceleration [m/s^2] at position r [m] (..., 3), the pole (unit) in the same axes.

    a = grad of -(mu / r) J3 (R_E / r)^3 P3(z / r), P3(s) = (5 s^3 - 3 s) / 2, z = k . r:
    a = -(5 mu J3 R_E^3 / (2 r^7)) [(3 z - 7 z^3 / r^2) r + (3 z^2 - 3 r^2 / 5) k]
    (in ECI, k = e_z: Vallado's a_x = -(5 J3 mu R^3 / (2 r^7)) x (3 z - 7 z^3 / r^2), ...).
    """
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    z = np.sum(pole * r, axis=-1, keepdims=True)
    c = 2.5 * mu * j3 * r_e**3
    return -c / rn**7 * ((3.0 * z - 7.0 * z**3 / rn**2) * r + (3.0 * z**2 - 0.6 * rn**2) * pole)


def j3_jerk(r, v, pole, mu, j3, r_e):
    """d/dt of :func:`j3_acceleration` along r_dot = v, for a pole fixed in these axes [m/s^3]:
    a = -c (A r + B k), A = 3 z r^-7 - 7 z^3 r^-9, B = 3 z^2 r^-7 - 3/5 r^-5."""
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    rd = np.sum(r * v, axis=-1, keepdims=True) / rn
    z, zd = np.sum(pole * r, axis=-1, keepdims=True), np.sum(pole * v, axis=-1, keepdims=True)
    A = 3.0 * z * rn**-7 - 7.0 * z**3 * rn**-9
    A_dot = (3.0 * zd * rn**-7 - 21.0 * z * rn**-8 * rd - 21.0 * z**2 * zd * rn**-9
             + 63.0 * z**3 * rn**-10 * rd)
    B_dot = 6.0 * z * zd * rn**-7 - 21.0 * z**2 * rn**-8 * rd + 3.0 * rn**-6 * rd
    return -2.5 * mu * j3 * r_e**3 * (A_dot * r + A * v + B_dot * pole)


def _flag(prm, i, code=None):
    """(n, 1) bool: prm[:, i] is on (non-zero), or equals ``code`` when given."""
    return (prm[:, i][:, None] != 0.0) if code is None else (prm[:, i][:, None] == code)


def leader_kinematics(x, prm):
    """The leader's orbit quantities for states x (n, 26), params (n, P).

    Returns a dict: ``R_il`` (n, 3, 3) LVLH -> ECI, ``r`` (n,) [m], ``r_dot`` (n,) [m/s],
    ``h`` (n,) [m^2/s], ``a_l`` (n, 3) the leader's perturbing acceleration in LVLH (zero when
    controlled) [m/s^2], ``w`` and ``w_dot`` (n, 3) the LVLH frame's angular velocity [rad/s] and
    acceleration [rad/s^2] in LVLH axes, ``pole`` (n, 3) the Earth's pole in LVLH, ``drag_l``
    (n, 3) the leader's drag force in ECI [N] (for its drag torque).
    """
    mu, re, j2, we, j3 = (prm[:, i][:, None] for i in (L.MU, L.RE, L.J2, L.WE, L.J3))
    m_l, cda_l = prm[:, L.M_L], prm[:, L.CDA_L]
    rl, vl = x[:, L.R_L], x[:, L.V_L]
    rn = np.linalg.norm(rl, axis=-1, keepdims=True)
    ez = np.broadcast_to(_EZ, rl.shape)
    use_drag, free = _flag(prm, L.USE_DRAG), _flag(prm, L.LEADER_MODE, L.FREE)
    a_j2 = pert.j2_acceleration(rl, ez, mu, j2, re) * _flag(prm, L.USE_J2)
    j_j2 = pert.j2_jerk(rl, vl, ez, mu, j2, re) * _flag(prm, L.USE_J2)
    a_d = pert.drag_acceleration(rl, vl, ez, cda_l, m_l, we, re) * use_drag
    sun = prm[:, L.SUN]  # ECI, unit
    a_srp = -(prm[:, L.P_SUN] * prm[:, L.CRA_L] / m_l)[:, None] * sun * _flag(prm, L.USE_SRP)
    a_j3 = j3_acceleration(rl, ez, mu, j3, re) * _flag(prm, L.USE_J3)
    j_j3 = j3_jerk(rl, vl, ez, mu, j3, re) * _flag(prm, L.USE_J3)
    a_p = (a_j2 + a_j3 + a_d + a_srp) * free
    a_tot = -mu * rl / rn**3 + a_p
    j_d = pert.drag_jerk(rl, vl, a_tot, ez, cda_l, m_l, we, re) * use_drag
    j_p = (j_j2 + j_j3 + j_d) * free  # the SRP acceleration is constant in ECI: no jerk

    R_il = lvlh_basis(rl, vl)
    e_r, e_t, e_h = R_il[..., 0], R_il[..., 1], R_il[..., 2]
    r = rn[:, 0]
    r_dot = np.sum(rl * vl, -1) / r
    h = np.linalg.norm(np.cross(rl, vl), axis=-1)
    a_r, a_t, a_h = (np.sum(a_p * e, -1) for e in (e_r, e_t, e_h))
    wx = r * a_h / h
    wz = h / r**2
    h_dot = r * a_t
    ah_dot = np.sum(j_p * e_h, -1) - wx * a_t
    wx_dot = r_dot * a_h / h + r * ah_dot / h - r * a_h * h_dot / h**2
    wz_dot = a_t / r - 2.0 * h * r_dot / r**3
    zeros = np.zeros_like(r)
    return {
        "R_il": R_il,
        "r": r,
        "r_dot": r_dot,
        "h": h,
        "a_l": np.stack([a_r, a_t, a_h], -1),
        "a_l_eci": a_tot,
        "w": np.stack([wx, zeros, wz], -1),
        "w_dot": np.stack([wx_dot, zeros, wz_dot], -1),
        "pole": R_il[:, 2, :],
        "drag_l": a_d * m_l[:, None],
    }


def leader_attitude(x, prm, kin=None):
    """Leader attitude quantities: ``R_l_lb`` (n, 3, 3) leader body -> LVLH, ``w_l`` (n, 3) its
    inertial rate in body axes, ``alpha_0`` (n, 3) its angular acceleration without its torques,
    ``tau_l`` (n, 3) its disturbance torques (rigid mode only), ``q_il`` (n, 4) its attitude in ECI.
    """
    kin = leader_kinematics(x, prm) if kin is None else kin
    n = x.shape[0]
    mode = prm[:, L.LEADER_ATTITUDE].astype(int)
    R_il = kin["R_il"]
    R_lb = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    w_l = kin["w"].copy()
    alpha0 = kin["w_dot"].copy()
    tau_l = np.zeros((n, 3))
    q_il = x[:, L.Q_L]
    R_i_lb = quat_to_dcm(q_il)
    held = mode == L.ATT_LVLH
    other = ~held
    R_lb[other] = (_mT(R_il) @ R_i_lb)[other]
    inertial = mode == L.ATT_INERTIAL
    w_l[inertial] = 0.0
    alpha0[inertial] = 0.0
    rigid = mode == L.ATT_RIGID
    if np.any(rigid):
        Jl = prm[:, L.J_L].reshape(n, 3, 3)
        Jl_inv = prm[:, L.JINV_L].reshape(n, 3, 3)
        wl = x[:, L.W_L]
        rb = _mv(_mT(R_i_lb), x[:, L.R_L])
        tq = pert.gravity_gradient_torque(rb, Jl, prm[:, L.MU][:, None]) * _flag(prm, L.USE_GG)
        dtq = pert.drag_torque(prm[:, L.CP_L], _mv(_mT(R_i_lb), kin["drag_l"]))
        tq = tq + dtq * (_flag(prm, L.USE_DRAG_TORQUE) & _flag(prm, L.USE_DRAG))
        a0 = -_mv(Jl_inv, np.cross(wl, _mv(Jl, wl)))
        w_l[rigid], alpha0[rigid], tau_l[rigid] = wl[rigid], a0[rigid], tq[rigid]
    if np.any(held):
        q_il = q_il.copy()
        q_il[held] = dcm_to_quat(R_il[held])
    return {"R_l_lb": R_lb, "w_l": w_l, "alpha_0": alpha0, "tau_l": tau_l, "q_il": q_il}


def system_matrices(x, u, prm):
    """The Euler-Lagrange terms at states x (n, 26) under inputs u (n, 6).

    Returns a dict with ``M``, ``C``, ``D`` (n, 6, 6), ``n``, ``U``, ``W`` (n, 6), ``Lambda``
    (n, 7, 6), and the intermediate ``Ct``, ``Dt``, ``Cr`` (n, 3, 3), ``b`` (n, 3).
    ``U`` is the input in the model's axes (the force turned into LVLH when it is given in body
    axes); ``W`` collects the perturbations.
    """
    x, u, prm = _broadcast(x, u, prm)
    kin = leader_kinematics(x, prm)
    att = leader_attitude(x, prm, kin)
    Jf = prm[:, L.J_F].reshape(x.shape[0], 3, 3)
    Ct, Dt, nt, rho = _translation_terms(x, prm, kin)
    Cr, nr, b, R_r, R_l_fb = _rotation_terms(x, Jf, att)
    Ft, Wr = _disturbances(x, prm, kin, att, rho, R_r, R_l_fb)

    force = u[:, :3]
    body = _flag(prm, L.FORCE_FRAME, L.FRAME_BODY)
    force = np.where(body, _mv(R_l_fb, force), force)
    M, C, D, Lam = _assembled(prm[:, L.M_F], Jf, Ct, Dt, Cr, x[:, L.Q_R])
    return {
        "M": M,
        "C": C,
        "D": D,
        "n": np.concatenate([nt, nr], -1),
        "U": np.concatenate([force, u[:, 3:]], -1),
        "W": np.concatenate([Ft, Wr], -1),
        "Lambda": Lam,
        "Ct": Ct,
        "Dt": Dt,
        "Cr": Cr,
        "b": b,
        "kin": kin,
        "att": att,
    }


def _translation_terms(x, prm, kin):
    """The relative translation's Ct, Dt (n, 3, 3) and nt (n, 3), and the follower's position
    from the Earth's centre rho (n, 3) [m, LVLH axes] (see the module docstring)."""
    mu = prm[:, L.MU][:, None]
    m_f = prm[:, L.M_F]
    r = kin["r"]
    w, w_dot = kin["w"], kin["w_dot"]
    rho = x[:, L.P] + np.stack([r, 0 * r, 0 * r], -1)
    r_f = np.linalg.norm(rho, axis=-1)
    Ct = 2.0 * m_f[:, None, None] * skew(w)
    Dt = m_f[:, None, None] * (
        skew(w_dot) + skew(w) @ skew(w) + (mu[:, 0] / r_f**3)[:, None, None] * np.eye(3)
    )
    nt = m_f[:, None] * mu * np.stack([r / r_f**3 - 1.0 / r**2, 0 * r, 0 * r], -1)
    return Ct, Dt, nt, rho


def _rotation_terms(x, Jf, att):
    """The relative rotation's Cr (n, 3, 3), nr and b = R_r^T w_l (n, 3), with R_r (follower
    body -> leader body) and R^l_fb (follower body -> LVLH), (n, 3, 3); ``Jf`` the follower's
    inertia (n, 3, 3), ``att`` :func:`leader_attitude`'s dict."""
    q_r, w_r = x[:, L.Q_R], x[:, L.W_R]
    R_r = quat_to_dcm(q_r)  # follower body -> leader body
    R_l_fb = att["R_l_lb"] @ R_r
    b = _mv(_mT(R_r), att["w_l"])
    Cr = Jf @ skew(b) + skew(b) @ Jf - skew(_mv(Jf, w_r + b))
    nr = _mv(skew(b) @ Jf, b) + _mv(Jf @ _mT(R_r), att["alpha_0"])
    return Cr, nr, b, R_r, R_l_fb


def _disturbances(x, prm, kin, att, rho, R_r, R_l_fb):
    """W's two halves: Ft (n, 3) [N, LVLH axes], the perturbing force on the follower less m_f
    times the leader's perturbing acceleration, and Wr (n, 3) [N m, follower body axes], the
    follower's disturbance torques less the leader's as they enter the relative rotation."""
    mu, re, j2, we, j3 = (prm[:, i][:, None] for i in (L.MU, L.RE, L.J2, L.WE, L.J3))
    m_f = prm[:, L.M_F]
    n_env = x.shape[0]
    Jf = prm[:, L.J_F].reshape(n_env, 3, 3)
    Jl_inv_ = prm[:, L.JINV_L].reshape(n_env, 3, 3)
    p, v, r = x[:, L.P], x[:, L.V], kin["r"]
    pole = kin["pole"]
    v_f = np.stack([kin["r_dot"], kin["h"] / r, 0 * r], -1) + v + np.cross(kin["w"], p)
    a_f = pert.j2_acceleration(rho, pole, mu, j2, re) * _flag(prm, L.USE_J2)
    a_f = a_f + j3_acceleration(rho, pole, mu, j3, re) * _flag(prm, L.USE_J3)
    a_df = pert.drag_acceleration(rho, v_f, pole, prm[:, L.CDA_F], m_f, we, re)
    a_df = a_df * _flag(prm, L.USE_DRAG)
    sun_l = _mv(_mT(kin["R_il"]), prm[:, L.SUN])  # LVLH
    a_srp = -(prm[:, L.P_SUN] * prm[:, L.CRA_F] / m_f)[:, None] * sun_l * _flag(prm, L.USE_SRP)
    Ft = m_f[:, None] * (a_f + a_df + a_srp - kin["a_l"])
    rho_b = _mv(_mT(R_l_fb), rho)
    tq = pert.gravity_gradient_torque(rho_b, Jf, mu) * _flag(prm, L.USE_GG)
    dtq = pert.drag_torque(prm[:, L.CP_F], _mv(_mT(R_l_fb), m_f[:, None] * a_df))
    tq = tq + dtq * (_flag(prm, L.USE_DRAG_TORQUE) & _flag(prm, L.USE_DRAG))
    Wr = tq - _mv(Jf @ _mT(R_r) @ Jl_inv_, att["tau_l"])
    return Ft, Wr


def _assembled(m_f, Jf, Ct, Dt, Cr, q_r):
    """M, C, D (n, 6, 6) and Lambda (n, 7, 6) from their 3x3 blocks (m_f (n,), Jf (n, 3, 3),
    q_r (n, 4))."""
    n_env = m_f.shape[0]
    I3 = np.eye(3)
    M = np.zeros((n_env, 6, 6))
    M[:, :3, :3] = m_f[:, None, None] * I3
    M[:, 3:, 3:] = Jf
    C = np.zeros((n_env, 6, 6))
    C[:, :3, :3], C[:, 3:, 3:] = Ct, Cr
    D = np.zeros((n_env, 6, 6))
    D[:, :3, :3] = Dt
    Lam = np.zeros((n_env, 7, 6))
    Lam[:, :3, :3] = I3
    Lam[:, 3:, 3:] = quat_T(q_r)
    return M, C, D, Lam


def derivative_reference(x, u, prm):
    """dx/dt (n, 26) from the matrix form: x2_dot = M^-1 (U + W - C x2 - D [p; 0] - n)."""
    x, u, prm = _broadcast(x, u, prm)
    sm = system_matrices(x, u, prm)
    x2 = np.concatenate([x[:, L.V], x[:, L.W_R]], -1)
    p0 = np.concatenate([x[:, L.P], np.zeros_like(x[:, L.P])], -1)
    rhs = sm["U"] + sm["W"] - _mv(sm["C"], x2) - _mv(sm["D"], p0) - sm["n"]
    x2_dot = np.linalg.solve(sm["M"], rhs[..., None])[..., 0]
    x1_dot = _mv(sm["Lambda"], x2)
    kin, att = sm["kin"], sm["att"]
    dx = np.zeros_like(x)
    dx[:, L.R_L] = x[:, L.V_L]
    dx[:, L.V_L] = kin["a_l_eci"]
    mode = prm[:, L.LEADER_ATTITUDE].astype(int)
    moving = (mode != L.ATT_LVLH)[:, None]
    wl = att["w_l"]
    dq_l = 0.5 * quat_mul(x[:, L.Q_L], np.concatenate([np.zeros((len(x), 1)), wl], -1))
    Jl_inv = prm[:, L.JINV_L].reshape(-1, 3, 3)
    alpha = att["alpha_0"] + _mv(Jl_inv, att["tau_l"])
    dx[:, L.Q_L] = dq_l * moving
    dx[:, L.W_L] = alpha * moving
    dx[:, L.P] = x1_dot[:, :3]
    dx[:, L.Q_R] = x1_dot[:, 3:]
    dx[:, L.V] = x2_dot[:, :3]
    dx[:, L.W_R] = x2_dot[:, 3:]
    return dx
