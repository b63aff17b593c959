"""The fast engine: the 6-DOF derivative and fixed-step RK4, compiled with numba.

The same equations as the matrix form in :mod:`formation_env.dynamics.model` (the readable
reference, which the tests hold this kernel equal to), written out in scalars so that one
derivative costs well under a microsecond. Vectors are tuples of three floats; nothing here
allocates inside the per-env loop. Layouts: :mod:`formation_env.dynamics.layout`.

Why numba: measured on this project's 2-core machine, a numpy derivative of this size costs
tens of microseconds in call overhead alone; the compiled one is about two orders faster and
batches over envs without Python in the loop (see ``benchmarks/dynamics_speed.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from formation_env.dynamics.atmosphere import H0, RHO0, SCALE

_CACHE = True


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
def _matvec(m, o, a):
    """(3, 3) row-major matrix stored at m[o:o+9] times a."""
    return (
        m[o] * a[0] + m[o + 1] * a[1] + m[o + 2] * a[2],
        m[o + 3] * a[0] + m[o + 4] * a[1] + m[o + 5] * a[2],
        m[o + 6] * a[0] + m[o + 7] * a[1] + m[o + 8] * a[2],
    )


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
def _drag_acc(rho_atm, u, beta):
    """Drag acceleration for air-relative velocity u; beta = C_d A / (2 m)."""
    s = -beta * rho_atm * _norm(u)
    return _scale(s, u)


# --- the derivative --------------------------------------------------------------------------
@njit(cache=_CACHE)
def derivative(x, u, prm, dx):
    """Write dx/dt of one state ``x`` (26,) under input ``u`` (6,), params ``prm`` into ``dx``."""
    mu, RE, J2, wE = prm[0], prm[1], prm[2], prm[3]
    m_f, m_l = prm[4], prm[5]
    c_j2 = 1.5 * mu * J2 * RE * RE
    use_j2 = prm[32] != 0.0
    use_drag = prm[33] != 0.0
    use_gg = prm[34] != 0.0
    use_dtq = prm[35] != 0.0
    free = prm[36] != 0.0
    att_mode = int(prm[37])
    body_force = prm[38] != 0.0
    kz = (0.0, 0.0, 1.0)

    # leader orbit, ECI
    rl = (x[0], x[1], x[2])
    vl = (x[3], x[4], x[5])
    rn = _norm(rl)
    a_grav = _scale(-mu / rn**3, rl)
    a_pl = (0.0, 0.0, 0.0)  # leader's perturbing acceleration (acts only when free)
    j_pl = (0.0, 0.0, 0.0)  # and its time derivative
    fd_l = (0.0, 0.0, 0.0)  # leader drag force (for the drag torque), ECI
    if use_drag:
        rho_l, H_l = _density(rn - RE)
        ul = _sub(vl, _scale(wE, _cross(kz, rl)))
        ad_l = _drag_acc(rho_l, ul, 0.5 * prm[25] / m_l)
        fd_l = _scale(m_l, ad_l)
    if free:
        if use_j2:
            a_pl = _add(a_pl, _j2_acc(rl, kz, c_j2))
            j_pl = _add(j_pl, _j2_jerk(rl, vl, kz, c_j2))
        if use_drag:
            a_pl = _add(a_pl, ad_l)
            a_tot = _add(a_grav, a_pl)
            ud = _sub(a_tot, _scale(wE, _cross(kz, vl)))
            un = _norm(ul)
            beta = 0.5 * prm[25] / m_l
            rhod = -rho_l * (_dot(rl, vl) / rn) / H_l
            und = _dot(ul, ud) / un
            jd = _scale(-beta, _add(_scale(rhod * un + rho_l * und, ul), _scale(rho_l * un, ud)))
            j_pl = _add(j_pl, jd)
    dx[0], dx[1], dx[2] = vl
    dx[3], dx[4], dx[5] = _add(a_grav, a_pl)

    # LVLH frame and its angular velocity / acceleration (LVLH components)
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
    w = (wx, 0.0, wz)
    wd = (wxd, 0.0, wzd)
    k_l = (e_r[2], e_t[2], e_h[2])  # Earth's pole in LVLH

    # leader attitude: w_l, alpha_l in leader body axes; R^l_lb as columns
    if att_mode == 0:  # held on LVLH
        wlb = w
        alpha = wd
        L0, L1, L2 = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
        for i in range(6, 13):
            dx[i] = 0.0
    else:
        q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
        I0, I1, I2 = _quat_dcm(q0, q1, q2, q3)  # columns of R^i_lb
        # R^l_lb = R^l_i R^i_lb: column j = (e_r . I_j, e_t . I_j, e_h . I_j)
        L0 = (_dot(e_r, I0), _dot(e_t, I0), _dot(e_h, I0))
        L1 = (_dot(e_r, I1), _dot(e_t, I1), _dot(e_h, I1))
        L2 = (_dot(e_r, I2), _dot(e_t, I2), _dot(e_h, I2))
        if att_mode == 1:  # held inertially
            wlb = (0.0, 0.0, 0.0)
            alpha = (0.0, 0.0, 0.0)
        else:  # rigid body
            wlb = (x[10], x[11], x[12])
            tau_l = (0.0, 0.0, 0.0)
            if use_gg:
                rb = _rows(I0, I1, I2, rl)
                tau_l = _add(tau_l, _scale(3.0 * mu / rn**5, _cross(rb, _matvec(prm, 15, rb))))
            if use_dtq and use_drag:
                fb = _rows(I0, I1, I2, fd_l)
                tau_l = _add(tau_l, _cross((prm[29], prm[30], prm[31]), fb))
            hl = _matvec(prm, 15, wlb)
            alpha = _matvec(prm, 48, _add(_scale(-1.0, _cross(wlb, hl)), tau_l))
        dx[6] = 0.5 * (-q1 * wlb[0] - q2 * wlb[1] - q3 * wlb[2])
        dx[7] = 0.5 * (q0 * wlb[0] + q2 * wlb[2] - q3 * wlb[1])
        dx[8] = 0.5 * (q0 * wlb[1] + q3 * wlb[0] - q1 * wlb[2])
        dx[9] = 0.5 * (q0 * wlb[2] + q1 * wlb[1] - q2 * wlb[0])
        dx[10], dx[11], dx[12] = alpha

    # relative attitude: R_r = R^lb_fb (columns), R^l_fb = R^l_lb R_r
    s0, s1, s2, s3 = x[19], x[20], x[21], x[22]
    C0, C1, C2 = _quat_dcm(s0, s1, s2, s3)
    F0 = _cols(L0, L1, L2, C0)  # columns of R^l_fb
    F1 = _cols(L0, L1, L2, C1)
    F2 = _cols(L0, L1, L2, C2)

    # relative translation, LVLH
    p = (x[13], x[14], x[15])
    pv = (x[16], x[17], x[18])
    rho = (rn + p[0], p[1], p[2])
    rf = _norm(rho)
    acc = _scale(-mu / rf**3, rho)
    acc = (acc[0] + mu / (rn * rn), acc[1], acc[2])
    fd_f = (0.0, 0.0, 0.0)
    if use_j2:
        acc = _add(acc, _j2_acc(rho, k_l, c_j2))
    if use_drag:
        vf = _add(_add((rd, hn / rn, 0.0), pv), _cross(w, p))
        uf = _sub(vf, _scale(wE, _cross(k_l, rho)))
        rho_f, _ = _density(rf - RE)
        ad_f = _drag_acc(rho_f, uf, 0.5 * prm[24] / m_f)
        acc = _add(acc, ad_f)
        fd_f = _scale(m_f, ad_f)
    if free:
        acc = _sub(acc, (a_r, a_t, a_h))
    force = (u[0], u[1], u[2])
    if body_force:
        force = _cols(F0, F1, F2, force)
    acc = _add(acc, _scale(1.0 / m_f, force))
    acc = _sub(acc, _scale(2.0, _cross(w, pv)))
    acc = _sub(acc, _cross(wd, p))
    acc = _sub(acc, _cross(w, _cross(w, p)))
    dx[13], dx[14], dx[15] = pv
    dx[16], dx[17], dx[18] = acc

    # relative rotation, follower body axes
    wr = (x[23], x[24], x[25])
    b = _rows(C0, C1, C2, wlb)  # R_r^T w_l
    wf = _add(wr, b)
    tau = (u[3], u[4], u[5])
    if use_gg:
        rb = _rows(F0, F1, F2, rho)  # R^fb_l rho
        tau = _add(tau, _scale(3.0 * mu / rf**5, _cross(rb, _matvec(prm, 6, rb))))
    if use_dtq and use_drag:
        tau = _add(tau, _cross((prm[26], prm[27], prm[28]), _rows(F0, F1, F2, fd_f)))
    hf = _matvec(prm, 6, wf)
    wfd = _matvec(prm, 39, _sub(tau, _cross(wf, hf)))
    wrd = _sub(_add(wfd, _cross(wr, b)), _rows(C0, C1, C2, alpha))
    dx[19] = 0.5 * (-s1 * wr[0] - s2 * wr[1] - s3 * wr[2])
    dx[20] = 0.5 * (s0 * wr[0] + s2 * wr[2] - s3 * wr[1])
    dx[21] = 0.5 * (s0 * wr[1] + s3 * wr[0] - s1 * wr[2])
    dx[22] = 0.5 * (s0 * wr[2] + s1 * wr[1] - s2 * wr[0])
    dx[23], dx[24], dx[25] = wrd


@njit(cache=_CACHE)
def derivative_batch(X, U, P, out):
    """dx/dt for a batch: X (n, 26), U (n, 6), P (n, PARAM_SIZE) -> out (n, 26)."""
    for i in range(X.shape[0]):
        derivative(X[i], U[i], P[i], out[i])


@njit(cache=_CACHE)
def _normalize_quats(x):
    for o in (6, 19):
        n = np.sqrt(x[o] ** 2 + x[o + 1] ** 2 + x[o + 2] ** 2 + x[o + 3] ** 2)
        for j in range(4):
            x[o + j] /= n


@njit(cache=_CACHE)
def rk4_batch(X, U, P, dt, substeps, out):
    """Advance each state of X (n, 26) by ``dt`` [s] with ``substeps`` classical RK4 steps.

    U (n, 6) is held constant over the step (zero-order hold); P (n, PARAM_SIZE). The two
    quaternions are renormalised after each substep. Writes the result into ``out`` (may be X).
    """
    n, m = X.shape
    h = dt / substeps
    x = np.empty(m)
    xt = np.empty(m)
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    for i in range(n):
        x[:] = X[i]
        u = U[i]
        prm = P[i]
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
