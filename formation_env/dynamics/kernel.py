"""The fast engine: the 6-DOF derivative and fixed-step RK4, compiled with numba.

The same equations as the matrix form in :mod:`formation_env.dynamics.model` (the readable
reference, which the tests hold this kernel equal to), written out in scalars so that one
derivative costs well under a microsecond. Vectors are tuples of three floats; nothing here
allocates inside the per-env loop. Layouts: :mod:`formation_env.dynamics.layout`, read through
its named constants (never bare indices).

Why numba: measured on this project's 2-core machine, a numpy derivative of this size costs
tens of microseconds in call overhead alone; the compiled one is about two orders faster and
batches over envs without Python in the loop (see ``benchmarks/dynamics_speed.py``).
"""

from __future__ import annotations

import threading
from collections import namedtuple

import numba
import numpy as np
from numba import njit, prange

from formation_env.dynamics import compile_cache
from formation_env.dynamics import layout as L
from formation_env.dynamics.atmosphere import H0, RHO0, SCALE

_CACHE = True
compile_cache.install()  # a notice while numba compiles; a damaged cache file is rebuilt

# The parallel batch must survive fork (gymnasium's AsyncVectorEnv, multiprocessing) and run
# beside torch's threads: GNU OpenMP, numba's pick when TBB is absent, kills a forked child
# that launches it. Unless the user chose a layer (NUMBA_THREADING_LAYER), ask for a fork-safe
# one (TBB when installed, else numba's own workqueue, made safe for concurrent callers by
# PARALLEL_LOCK below).
if numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "forksafe"


# --- 3-vector algebra on tuples -------------------------------------------------------------
@njit(cache=_CACHE, inline="always")
def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=_CACHE, inline="always")
def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=_CACHE, inline="always")
def _scale(k, a):
    return (k * a[0], k * a[1], k * a[2])


@njit(cache=_CACHE, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=_CACHE, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=_CACHE, inline="always")
def _norm(a):
    return np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=_CACHE, inline="always")
def _rows(c0, c1, c2, a):
    """M a for the matrix with rows c0, c1, c2."""
    return (_dot(c0, a), _dot(c1, a), _dot(c2, a))


@njit(cache=_CACHE, inline="always")
def _cols(c0, c1, c2, a):
    """M a for the matrix with columns c0, c1, c2."""
    return (
        c0[0] * a[0] + c1[0] * a[1] + c2[0] * a[2],
        c0[1] * a[0] + c1[1] * a[1] + c2[1] * a[2],
        c0[2] * a[0] + c1[2] * a[1] + c2[2] * a[2],
    )


@njit(cache=_CACHE, inline="always")
def _quat_dcm(q0, q1, q2, q3):
    """Columns of R(q) (b -> a) for q = q_ab."""
    c0 = (
        1.0 - 2.0 * (q2 * q2 + q3 * q3),
        2.0 * (q1 * q2 + q0 * q3),
        2.0 * (q1 * q3 - q0 * q2),
    )
    c1 = (
        2.0 * (q1 * q2 - q0 * q3),
        1.0 - 2.0 * (q1 * q1 + q3 * q3),
        2.0 * (q2 * q3 + q0 * q1),
    )
    c2 = (
        2.0 * (q1 * q3 + q0 * q2),
        2.0 * (q2 * q3 - q0 * q1),
        1.0 - 2.0 * (q1 * q1 + q2 * q2),
    )
    return c0, c1, c2


# --- perturbations ---------------------------------------------------------------------------
@njit(cache=_CACHE)
def _density(h):
    """Vallado piecewise-exponential density [kg/m^3] and scale height [m] at altitude h [m]."""
    k = np.searchsorted(H0, h, side="right") - 1
    if k < 0:
        k = 0
    return RHO0[k] * np.exp(-(h - H0[k]) / SCALE[k]), SCALE[k]


@njit(cache=_CACHE, inline="always")
def _j2_acc(r, k, c):
    """J2 acceleration at position r, pole k (unit, same axes), c = 3/2 mu J2 R_E^2."""
    rn = _norm(r)
    z = _dot(k, r)
    f = -c / rn**5
    g = 1.0 - 5.0 * z * z / (rn * rn)
    return (
        f * (g * r[0] + 2.0 * z * k[0]),
        f * (g * r[1] + 2.0 * z * k[1]),
        f * (g * r[2] + 2.0 * z * k[2]),
    )


@njit(cache=_CACHE, inline="always")
def _j2_jerk(r, v, k, c):
    """Time derivative of the J2 acceleration along (r, v), for a pole k fixed in these axes."""
    rn = _norm(r)
    rd = _dot(r, v) / rn
    z = _dot(k, r)
    zd = _dot(k, v)
    f = rn**-5 - 5.0 * z * z * rn**-7
    fd = -5.0 * rn**-6 * rd - 5.0 * (2.0 * z * zd * rn**-7 - 7.0 * z * z * rn**-8 * rd)
    gd = 2.0 * zd * rn**-5 - 10.0 * z * rn**-6 * rd
    return _scale(-c, _add(_add(_scale(fd, r), _scale(f, v)), _scale(gd, k)))


@njit(cache=_CACHE, inline="always")
def _j3_acc(r, k, c):
    """J3 acceleration at position r, pole k (unit, same axes), c = 5/2 mu J3 R_E^3:
    -(c / r^7) [(3 z - 7 z^3 / r^2) r + (3 z^2 - 3 r^2 / 5) k], z = k . r (Vallado's
    component form written for any axes; the gradient of -(mu / r) J3 (R_E / r)^3 P3(z / r))."""
    rn = _norm(r)
    z = _dot(k, r)
    r2 = rn * rn
    f = -c / rn**7
    g = 3.0 * z - 7.0 * z * z * z / r2
    h = 3.0 * z * z - 0.6 * r2
    return (f * (g * r[0] + h * k[0]), f * (g * r[1] + h * k[1]), f * (g * r[2] + h * k[2]))


@njit(cache=_CACHE, inline="always")
def _j3_jerk(r, v, k, c):
    """Time derivative of the J3 acceleration along (r, v), for a pole k fixed in these axes:
    a = -c (A r + B k), A = 3 z r^-7 - 7 z^3 r^-9, B = 3 z^2 r^-7 - 3/5 r^-5."""
    rn = _norm(r)
    rd = _dot(r, v) / rn
    z = _dot(k, r)
    zd = _dot(k, v)
    A = 3.0 * z * rn**-7 - 7.0 * z**3 * rn**-9
    Ad = 3.0 * zd * rn**-7 - 21.0 * z * rn**-8 * rd - 21.0 * z * z * zd * rn**-9 \
        + 63.0 * z**3 * rn**-10 * rd
    Bd = 6.0 * z * zd * rn**-7 - 21.0 * z * z * rn**-8 * rd + 3.0 * rn**-6 * rd
    return _scale(-c, _add(_add(_scale(Ad, r), _scale(A, v)), _scale(Bd, k)))


@njit(cache=_CACHE, inline="always")
def _drag_acc(rho_atm, u, beta):
    """Drag acceleration for air-relative velocity u; beta = C_d A / (2 m)."""
    s = -beta * rho_atm * _norm(u)
    return _scale(s, u)


# --- the parameters as a record of scalars and tuples (read once per derivative) ----------------
#: What the derivative reads from the packed vector (:mod:`formation_env.dynamics.layout`):
#: scalars, 3-tuples and row-major 9-tuples. A record of plain values keeps numba's array
#: reference counting out of the block functions below.
Prm = namedtuple("Prm", "mu re j2 we m_f m_l j_f j_l jinv_f jinv_l cda_f cda_l cp_f cp_l "
                 "p_sun cra_f cra_l sun j3")


@njit(cache=_CACHE, inline="always")
def _vec(a, o):
    return (a[o], a[o + 1], a[o + 2])


@njit(cache=_CACHE, inline="always")
def _mat(a, o):
    return (a[o], a[o + 1], a[o + 2], a[o + 3], a[o + 4], a[o + 5], a[o + 6], a[o + 7], a[o + 8])


@njit(cache=_CACHE, inline="always")
def _record(prm):
    """The :class:`Prm` record of one packed parameter vector."""
    return Prm(prm[L.MU], prm[L.RE], prm[L.J2], prm[L.WE], prm[L.M_F], prm[L.M_L],
               _mat(prm, L.J_F.start), _mat(prm, L.J_L.start), _mat(prm, L.JINV_F.start),
               _mat(prm, L.JINV_L.start), prm[L.CDA_F], prm[L.CDA_L], _vec(prm, L.CP_F.start),
               _vec(prm, L.CP_L.start), prm[L.P_SUN], prm[L.CRA_F], prm[L.CRA_L],
               _vec(prm, L.SUN.start), prm[L.J3])


@njit(cache=_CACHE, inline="always")
def _mv(m, a):
    """(3, 3) row-major matrix m (a 9-tuple) times a."""
    return (
        m[0] * a[0] + m[1] * a[1] + m[2] * a[2],
        m[3] * a[0] + m[4] * a[1] + m[5] * a[2],
        m[6] * a[0] + m[7] * a[1] + m[8] * a[2],
    )


@njit(cache=_CACHE, inline="always")
def _quat_rate(q0, q1, q2, q3, w):
    """1/2 q (x) (0, w), a 4-tuple."""
    return (
        0.5 * (-q1 * w[0] - q2 * w[1] - q3 * w[2]),
        0.5 * (q0 * w[0] + q2 * w[2] - q3 * w[1]),
        0.5 * (q0 * w[1] + q3 * w[0] - q1 * w[2]),
        0.5 * (q0 * w[2] + q1 * w[1] - q2 * w[0]),
    )


@njit(cache=_CACHE, inline="always")
def _srp_acc(pr, cra, m, sun):
    """Cannonball solar radiation pressure acceleration -P_sun C_r A / m s (s: unit, to the Sun)."""
    return _scale(-pr.p_sun * cra / m, sun)


# --- the derivative, block by block ------------------------------------------------------------
@njit(cache=_CACHE, inline="always")
def _leader_orbit(pr, rl, vl, free, use_j2, use_drag, use_srp, use_j3, c_j2, c_j3, kz):
    """The leader's ECI translation: returns its acceleration dv_l/dt, |r_l|, its perturbing
    acceleration a_pl (acting only when free) and the time derivative j_pl, and its drag force
    fd_l (ECI, for the drag torque)."""
    rn = _norm(rl)
    a_grav = _scale(-pr.mu / rn**3, rl)
    a_pl = (0.0, 0.0, 0.0)
    j_pl = (0.0, 0.0, 0.0)
    fd_l = (0.0, 0.0, 0.0)
    if use_drag:
        rho_l, H_l = _density(rn - pr.re)
        ul = _sub(vl, _scale(pr.we, _cross(kz, rl)))
        ad_l = _drag_acc(rho_l, ul, 0.5 * pr.cda_l / pr.m_l)
        fd_l = _scale(pr.m_l, ad_l)
    if free:
        if use_j2:
            a_pl = _add(a_pl, _j2_acc(rl, kz, c_j2))
            j_pl = _add(j_pl, _j2_jerk(rl, vl, kz, c_j2))
        if use_j3:
            a_pl = _add(a_pl, _j3_acc(rl, kz, c_j3))
            j_pl = _add(j_pl, _j3_jerk(rl, vl, kz, c_j3))
        if use_drag:
            a_pl = _add(a_pl, ad_l)
            a_tot = _add(a_grav, a_pl)
            ud = _sub(a_tot, _scale(pr.we, _cross(kz, vl)))
            un = _norm(ul)
            beta = 0.5 * pr.cda_l / pr.m_l
            rhod = -rho_l * (_dot(rl, vl) / rn) / H_l
            und = _dot(ul, ud) / un
            jd = _scale(-beta, _add(_scale(rhod * un + rho_l * und, ul), _scale(rho_l * un, ud)))
            j_pl = _add(j_pl, jd)
        if use_srp:  # constant in ECI: no jerk
            a_pl = _add(a_pl, _srp_acc(pr, pr.cra_l, pr.m_l, pr.sun))
    return _add(a_grav, a_pl), rn, a_pl, j_pl, fd_l


@njit(cache=_CACHE, inline="always")
def _lvlh_frame(rl, vl, rn, a_pl, j_pl):
    """LVLH axes (ECI), and the frame's angular velocity w and acceleration wd (LVLH
    components); also r_dot, |h| and a_pl's LVLH components."""
    e_r = _scale(1.0 / rn, rl)
    hv = _cross(rl, vl)
    hn = _norm(hv)
    e_h = _scale(1.0 / hn, hv)
    e_t = _cross(e_h, e_r)
    rd = _dot(rl, vl) / rn
    a_r, a_t, a_h = _dot(a_pl, e_r), _dot(a_pl, e_t), _dot(a_pl, e_h)
    wx = rn * a_h / hn
    wz = hn / (rn * rn)
    hd = rn * a_t
    ah_d = _dot(j_pl, e_h) - wx * a_t
    wxd = rd * a_h / hn + rn * ah_d / hn - rn * a_h * hd / (hn * hn)
    wzd = a_t / rn - 2.0 * hn * rd / rn**3
    return e_r, e_t, e_h, rd, hn, (wx, 0.0, wz), (wxd, 0.0, wzd), (a_r, a_t, a_h)


@njit(cache=_CACHE, inline="always")
def _leader_attitude(pr, att_mode, use_gg, use_dtq, use_drag, q, w_state, rl, rn, fd_l, e_r,
                     e_t, e_h, w, wd):
    """The leader's attitude: returns its body rate w_l and acceleration alpha_l (leader body
    axes), the columns of R^l_lb (leader body -> LVLH), and the rates of q_il and w_l."""
    zero3 = (0.0, 0.0, 0.0)
    if att_mode == L.ATT_LVLH:  # held on LVLH: q_il, w_l unused
        return (w, wd, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0),
                (0.0, 0.0, 0.0, 0.0), zero3)
    I0, I1, I2 = _quat_dcm(q[0], q[1], q[2], q[3])  # columns of R^i_lb
    # R^l_lb = R^l_i R^i_lb: column j = (e_r . I_j, e_t . I_j, e_h . I_j)
    L0 = (_dot(e_r, I0), _dot(e_t, I0), _dot(e_h, I0))
    L1 = (_dot(e_r, I1), _dot(e_t, I1), _dot(e_h, I1))
    L2 = (_dot(e_r, I2), _dot(e_t, I2), _dot(e_h, I2))
    if att_mode == L.ATT_INERTIAL:  # held inertially
        wlb = zero3
        alpha = zero3
    else:  # rigid body
        wlb = w_state
        tau_l = zero3
        if use_gg:
            rb = _rows(I0, I1, I2, rl)
            tau_l = _add(tau_l, _scale(3.0 * pr.mu / rn**5, _cross(rb, _mv(pr.j_l, rb))))
        if use_dtq and use_drag:
            fb = _rows(I0, I1, I2, fd_l)
            tau_l = _add(tau_l, _cross(pr.cp_l, fb))
        hl = _mv(pr.j_l, wlb)
        alpha = _mv(pr.jinv_l, _add(_scale(-1.0, _cross(wlb, hl)), tau_l))
    return wlb, alpha, L0, L1, L2, _quat_rate(q[0], q[1], q[2], q[3], wlb), alpha


@njit(cache=_CACHE, inline="always")
def _relative_translation(pr, p, pv, force, free, use_j2, use_drag, use_srp, use_j3, body_force,
                          c_j2, c_j3, rn, rd, hn, w, wd, k_l, a_rth, sun_l, F0, F1, F2):
    """The follower's relative translation in LVLH: returns p_ddot, its position rho from the
    Earth's centre (LVLH axes), |rho| and its drag force fd_f (LVLH)."""
    mu, m_f = pr.mu, pr.m_f
    rho = (rn + p[0], p[1], p[2])
    rf = _norm(rho)
    acc = _scale(-mu / rf**3, rho)
    acc = (acc[0] + mu / (rn * rn), acc[1], acc[2])
    fd_f = (0.0, 0.0, 0.0)
    if use_j2:
        acc = _add(acc, _j2_acc(rho, k_l, c_j2))
    if use_j3:
        acc = _add(acc, _j3_acc(rho, k_l, c_j3))
    if use_drag:
        vf = _add(_add((rd, hn / rn, 0.0), pv), _cross(w, p))
        uf = _sub(vf, _scale(pr.we, _cross(k_l, rho)))
        rho_f, _ = _density(rf - pr.re)
        ad_f = _drag_acc(rho_f, uf, 0.5 * pr.cda_f / m_f)
        acc = _add(acc, ad_f)
        fd_f = _scale(m_f, ad_f)
    if use_srp:
        acc = _add(acc, _srp_acc(pr, pr.cra_f, m_f, sun_l))
    if free:
        acc = _sub(acc, a_rth)
    if body_force:
        force = _cols(F0, F1, F2, force)
    acc = _add(acc, _scale(1.0 / m_f, force))
    acc = _sub(acc, _scale(2.0, _cross(w, pv)))
    acc = _sub(acc, _cross(wd, p))
    acc = _sub(acc, _cross(w, _cross(w, p)))
    return acc, rho, rf, fd_f


@njit(cache=_CACHE, inline="always")
def _relative_rotation(pr, wr, tau, use_gg, use_dtq, use_drag, rho, rf, fd_f, wlb, alpha, C0,
                       C1, C2, F0, F1, F2):
    """The relative angular acceleration, follower body axes."""
    b = _rows(C0, C1, C2, wlb)  # R_r^T w_l
    wf = _add(wr, b)
    if use_gg:
        rb = _rows(F0, F1, F2, rho)  # R^fb_l rho
        tau = _add(tau, _scale(3.0 * pr.mu / rf**5, _cross(rb, _mv(pr.j_f, rb))))
    if use_dtq and use_drag:
        tau = _add(tau, _cross(pr.cp_f, _rows(F0, F1, F2, fd_f)))
    hf = _mv(pr.j_f, wf)
    wfd = _mv(pr.jinv_f, _sub(tau, _cross(wf, hf)))
    return _sub(_add(wfd, _cross(wr, b)), _rows(C0, C1, C2, alpha))


@njit(cache=_CACHE, inline="always")
def _put3(dx, o, a):
    dx[o], dx[o + 1], dx[o + 2] = a


@njit(cache=_CACHE, inline="always")
def _put4(dx, o, a):
    dx[o], dx[o + 1], dx[o + 2], dx[o + 3] = a


@njit(cache=_CACHE)
def derivative(x, u, prm, dx):
    """Write dx/dt of one state ``x`` (STATE_SIZE,) under input ``u`` (6,), params ``prm``
    (PARAM_SIZE,) into ``dx``: read the arrays into named values, run the blocks, write dx."""
    pr = _record(prm)
    c_j2 = 1.5 * pr.mu * pr.j2 * pr.re * pr.re
    use_j2 = prm[L.USE_J2] != 0.0
    use_drag = prm[L.USE_DRAG] != 0.0
    use_gg = prm[L.USE_GG] != 0.0
    use_dtq = prm[L.USE_DRAG_TORQUE] != 0.0
    use_srp = prm[L.USE_SRP] != 0.0
    use_j3 = prm[L.USE_J3] != 0.0
    c_j3 = 2.5 * pr.mu * pr.j3 * pr.re**3
    free = prm[L.LEADER_MODE] == L.FREE
    att_mode = int(prm[L.LEADER_ATTITUDE])
    body_force = prm[L.FORCE_FRAME] == L.FRAME_BODY
    kz = (0.0, 0.0, 1.0)
    rl, vl = _vec(x, L.R_L.start), _vec(x, L.V_L.start)
    o, a = L.Q_L.start, L.Q_R.start
    q_l, q_r = (x[o], x[o + 1], x[o + 2], x[o + 3]), (x[a], x[a + 1], x[a + 2], x[a + 3])
    w_l, wr = _vec(x, L.W_L.start), _vec(x, L.W_R.start)
    p, pv = _vec(x, L.P.start), _vec(x, L.V.start)

    a_l, rn, a_pl, j_pl, fd_l = _leader_orbit(pr, rl, vl, free, use_j2, use_drag, use_srp,
                                              use_j3, c_j2, c_j3, kz)
    e_r, e_t, e_h, rd, hn, w, wd, a_rth = _lvlh_frame(rl, vl, rn, a_pl, j_pl)
    k_l = (e_r[2], e_t[2], e_h[2])  # Earth's pole in LVLH
    sun_l = (_dot(e_r, pr.sun), _dot(e_t, pr.sun), _dot(e_h, pr.sun))  # the Sun in LVLH
    wlb, alpha, L0, L1, L2, dq_l, dw_l = _leader_attitude(
        pr, att_mode, use_gg, use_dtq, use_drag, q_l, w_l, rl, rn, fd_l, e_r, e_t, e_h, w, wd)
    # relative attitude: R_r = R^lb_fb (columns), R^l_fb = R^l_lb R_r
    C0, C1, C2 = _quat_dcm(q_r[0], q_r[1], q_r[2], q_r[3])
    F0 = _cols(L0, L1, L2, C0)  # columns of R^l_fb
    F1 = _cols(L0, L1, L2, C1)
    F2 = _cols(L0, L1, L2, C2)
    acc, rho, rf, fd_f = _relative_translation(
        pr, p, pv, (u[0], u[1], u[2]), free, use_j2, use_drag, use_srp, use_j3, body_force, c_j2,
        c_j3, rn, rd, hn, w, wd, k_l, a_rth, sun_l, F0, F1, F2)
    wrd = _relative_rotation(pr, wr, (u[3], u[4], u[5]), use_gg, use_dtq, use_drag, rho, rf,
                             fd_f, wlb, alpha, C0, C1, C2, F0, F1, F2)

    _put3(dx, L.R_L.start, vl)
    _put3(dx, L.V_L.start, a_l)
    _put4(dx, L.Q_L.start, dq_l)
    _put3(dx, L.W_L.start, dw_l)
    _put3(dx, L.P.start, pv)
    _put3(dx, L.V.start, acc)
    _put4(dx, L.Q_R.start, _quat_rate(q_r[0], q_r[1], q_r[2], q_r[3], wr))
    _put3(dx, L.W_R.start, wrd)


@njit(cache=_CACHE)
def derivative_batch(X, U, P, out):
    """dx/dt for a batch: X (n, 26), U (n, 6), P (n, PARAM_SIZE) -> out (n, 26)."""
    for i in range(X.shape[0]):
        derivative(X[i], U[i], P[i], out[i])


@njit(cache=_CACHE)
def _normalize_quats(x):
    for o in (L.Q_L.start, L.Q_R.start):
        n = np.sqrt(x[o] ** 2 + x[o + 1] ** 2 + x[o + 2] ** 2 + x[o + 3] ** 2)
        for j in range(4):
            x[o + j] /= n


@njit(cache=_CACHE, inline="always")
def _rk4_row(X, U, P, i, h, substeps, out, x, xt, k1, k2, k3, k4):
    """Row i of :func:`rk4_batch`, with the given work arrays."""
    m = X.shape[1]
    x[:] = X[i]
    u = U[i]
    prm = P[i] if P.shape[0] > 1 else P[0]
    for _ in range(substeps):
        derivative(x, u, prm, k1)
        for j in range(m):
            xt[j] = x[j] + 0.5 * h * k1[j]
        derivative(xt, u, prm, k2)
        for j in range(m):
            xt[j] = x[j] + 0.5 * h * k2[j]
        derivative(xt, u, prm, k3)
        for j in range(m):
            xt[j] = x[j] + h * k3[j]
        derivative(xt, u, prm, k4)
        for j in range(m):
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        _normalize_quats(x)
    out[i, :] = x


@njit(cache=_CACHE)
def _rk4_serial(X, U, P, dt, substeps, out):
    m = X.shape[1]
    x, xt = np.empty(m), np.empty(m)
    k1, k2, k3, k4 = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    for i in range(X.shape[0]):
        _rk4_row(X, U, P, i, dt / substeps, substeps, out, x, xt, k1, k2, k3, k4)


#: Rows per parallel chunk (each chunk allocates its work arrays once).
_CHUNK = 16


@njit(cache=_CACHE, parallel=True)
def _rk4_parallel(X, U, P, dt, substeps, out):
    n, m = X.shape
    for c in prange((n + _CHUNK - 1) // _CHUNK):
        x, xt = np.empty(m), np.empty(m)
        k1, k2, k3, k4 = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            _rk4_row(X, U, P, i, dt / substeps, substeps, out, x, xt, k1, k2, k3, k4)


#: Batches of at least this many rows run on all cores (numba ``prange``); smaller ones, and the
#: single env, stay on the calling thread and pay no threading overhead.
PARALLEL_MIN_ROWS = 64
#: One parallel launch at a time: numba's ``workqueue`` threading layer (the one always present)
#: is not safe for concurrent launches from several Python threads.
PARALLEL_LOCK = threading.Lock()


def rk4_batch(X, U, P, dt, substeps, out):
    """Advance each state of X (n, STATE_SIZE) by ``dt`` [s] with ``substeps`` classical RK4
    steps.

    U (n, 6) is held constant over the step (zero-order hold); P (n, PARAM_SIZE), or
    (1, PARAM_SIZE) shared by every row. The two
    quaternions are renormalised after each substep. Writes the result into ``out`` (may be X).
    Rows are independent, so the result is the same bit for bit whether a batch of
    :data:`PARALLEL_MIN_ROWS` rows or more runs on several threads or a smaller one on one.
    """
    if X.shape[0] < PARALLEL_MIN_ROWS or numba.config.NUMBA_NUM_THREADS < 2:
        _rk4_serial(X, U, P, dt, substeps, out)
        return
    with PARALLEL_LOCK:
        _rk4_parallel(X, U, P, dt, substeps, out)
