"""The fast engine: the 6-DOF derivative and fixed-step RK4, compiled with numba.

The same equations as the matrix form in :mod:`formation_env.dynamics.model` (the readable
reference, which the tests hold this kernel equal to), written out in scalars so that one
derivative costs well under a microsecond. Vectors are tuples of three floats (their algebra:
:mod:`formation_env.dynamics.vec3`); nothing here allocates inside the per-env loop. The
derivative's blocks pass named records of plain values (:class:`Prm`, :class:`Switches`,
:class:`Lvlh`, :class:`LeaderAttitude`, :class:`Follower`), which numba reads by field name and,
all being inlined, keeps in registers. Layouts: :mod:`formation_env.dynamics.layout`, read
through its named constants (never bare indices).

Why numba: measured on this project's 2-core machine, a numpy derivative of this size costs
tens of microseconds in call overhead alone; the compiled one is about two orders faster and
batches over envs without Python in the loop (see ``benchmarks/dynamics_speed.py``).
"""

from __future__ import annotations

import threading
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from formation_env.dynamics import compile_cache
from formation_env.dynamics import layout as L
from formation_env.dynamics.accelerations import (
    drag_acc,
    j2_acc,
    j2_jerk,
    j3_acc,
    j3_jerk,
    srp_acc,
)
from formation_env.dynamics.atmosphere import H0, RHO0, SCALE
from formation_env.dynamics.vec3 import (
    add,
    cols,
    cross,
    dot,
    mv,
    norm,
    quat_dcm,
    quat_rate,
    rows,
    scale,
    sub,
)

_CACHE = True
compile_cache.install()  # a notice while numba compiles; a damaged cache file is rebuilt

# The parallel batch must survive fork (gymnasium's AsyncVectorEnv, multiprocessing) and run
# beside torch's threads: GNU OpenMP, numba's pick when TBB is absent, kills a forked child
# that launches it. Unless the user chose a layer (NUMBA_THREADING_LAYER), ask for a fork-safe
# one (TBB when installed, else numba's own workqueue, made safe for concurrent callers by
# PARALLEL_LOCK below).
if numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "forksafe"


# --- the atmosphere's density (the perturbing accelerations: accelerations.py) -----------------
@njit(cache=_CACHE)
def _density(h):
    """Vallado piecewise-exponential density [kg/m^3] and scale height [m] at altitude h [m]."""
    k = np.searchsorted(H0, h, side="right") - 1
    if k < 0:
        k = 0
    return RHO0[k] * np.exp(-(h - H0[k]) / SCALE[k]), SCALE[k]


# --- the records the blocks pass (read by field name; all of plain values) ----------------------
class Prm(NamedTuple):
    """What the derivative reads from the packed parameter vector
    (:mod:`formation_env.dynamics.layout`): scalars, 3-tuples and row-major 9-tuples, and the two
    zonal coefficients derived from them. A record of plain values keeps numba's array reference
    counting out of the block functions below. SI units; ``_f`` the follower, ``_l`` the
    leader."""

    mu: float
    re: float
    j2: float
    we: float
    m_f: float
    m_l: float
    j_f: tuple  # inertia (body axes), row-major 9-tuple
    j_l: tuple
    jinv_f: tuple
    jinv_l: tuple
    cda_f: float
    cda_l: float
    cp_f: tuple  # centre of pressure (body axes)
    cp_l: tuple
    p_sun: float
    cra_f: float
    cra_l: float
    sun: tuple  # unit vector to the Sun, ECI
    j3: float
    c_j2: float  # 3/2 mu J2 R_E^2
    c_j3: float  # 5/2 mu J3 R_E^3


class Switches(NamedTuple):
    """The model's options, read once per derivative from the packed parameter vector."""

    free: bool  # the leader is free: its perturbations move it, and so the LVLH frame
    att_mode: int  # the leader's attitude: L.ATT_LVLH, L.ATT_INERTIAL or L.ATT_RIGID
    body_force: bool  # the input force is in follower body axes (else LVLH)
    use_j2: bool
    use_j3: bool
    use_drag: bool
    use_srp: bool
    use_gg: bool  # gravity-gradient torques
    use_dtq: bool  # drag torques (acting only with use_drag)


class Lvlh(NamedTuple):
    """The leader's LVLH frame at this instant, and what the follower's blocks read of the
    leader's orbit."""

    e_r: tuple  # the axes (ECI): radial,
    e_t: tuple  # along-track,
    e_h: tuple  # orbit normal
    rn: float  # |r_l| [m]
    rd: float  # its rate [m/s]
    hn: float  # |h| = |r_l x v_l| [m^2/s]
    w: tuple  # the frame's angular velocity [rad/s], LVLH axes
    wd: tuple  # its rate [rad/s^2], LVLH axes
    a_p: tuple  # the leader's perturbing acceleration [m/s^2], LVLH axes (zero if controlled)
    pole: tuple  # the Earth's pole, LVLH axes
    sun: tuple  # the unit vector to the Sun, LVLH axes


class LeaderAttitude(NamedTuple):
    """The leader's attitude at this instant (all but ``dcm`` in leader body axes)."""

    w: tuple  # inertial body rate w_l [rad/s]
    alpha: tuple  # angular acceleration [rad/s^2]
    dcm: tuple  # the columns of R^l_lb (leader body -> LVLH), three 3-tuples
    dq: tuple  # rate of q_il (a 4-tuple; zero when held on LVLH)
    dw: tuple  # rate of the state's w_l (zero when held on LVLH)


class Follower(NamedTuple):
    """Where the follower is, for its torques."""

    rho: tuple  # position from the Earth's centre [m], LVLH axes
    r: float  # |rho| [m]
    drag: tuple  # drag force [N], LVLH axes (zero without drag)


@njit(cache=_CACHE, inline="always")
def _vec(a, o):
    return (a[o], a[o + 1], a[o + 2])


@njit(cache=_CACHE, inline="always")
def _mat(a, o):
    return (a[o], a[o + 1], a[o + 2], a[o + 3], a[o + 4], a[o + 5], a[o + 6], a[o + 7], a[o + 8])


@njit(cache=_CACHE, inline="always")
def _record(prm):
    """The :class:`Prm` record of one packed parameter vector."""
    mu, re = prm[L.MU], prm[L.RE]
    return Prm(mu, re, prm[L.J2], prm[L.WE], prm[L.M_F], prm[L.M_L],
               _mat(prm, L.J_F.start), _mat(prm, L.J_L.start), _mat(prm, L.JINV_F.start),
               _mat(prm, L.JINV_L.start), prm[L.CDA_F], prm[L.CDA_L], _vec(prm, L.CP_F.start),
               _vec(prm, L.CP_L.start), prm[L.P_SUN], prm[L.CRA_F], prm[L.CRA_L],
               _vec(prm, L.SUN.start), prm[L.J3], 1.5 * mu * prm[L.J2] * re * re,
               2.5 * mu * prm[L.J3] * re**3)


@njit(cache=_CACHE, inline="always")
def _switches(prm):
    """The :class:`Switches` of one packed parameter vector."""
    return Switches(
        free=prm[L.LEADER_MODE] == L.FREE,
        att_mode=int(prm[L.LEADER_ATTITUDE]),
        body_force=prm[L.FORCE_FRAME] == L.FRAME_BODY,
        use_j2=prm[L.USE_J2] != 0.0,
        use_j3=prm[L.USE_J3] != 0.0,
        use_drag=prm[L.USE_DRAG] != 0.0,
        use_srp=prm[L.USE_SRP] != 0.0,
        use_gg=prm[L.USE_GG] != 0.0,
        use_dtq=prm[L.USE_DRAG_TORQUE] != 0.0,
    )


# --- the derivative, block by block ------------------------------------------------------------
@njit(cache=_CACHE, inline="always")
def _leader_orbit(pr, sw, rl, vl):
    """The leader's ECI translation: returns its acceleration dv_l/dt, |r_l|, its perturbing
    acceleration a_pl (acting only when free) and the time derivative j_pl, and its drag force
    fd_l (ECI, for the drag torque)."""
    kz = (0.0, 0.0, 1.0)  # the Earth's pole
    rn = norm(rl)
    a_grav = scale(-pr.mu / rn**3, rl)
    a_pl = (0.0, 0.0, 0.0)
    j_pl = (0.0, 0.0, 0.0)
    fd_l = (0.0, 0.0, 0.0)
    if sw.use_drag:
        rho_l, H_l = _density(rn - pr.re)
        ul = sub(vl, scale(pr.we, cross(kz, rl)))
        ad_l = drag_acc(rho_l, ul, 0.5 * pr.cda_l / pr.m_l)
        fd_l = scale(pr.m_l, ad_l)
    if sw.free:
        if sw.use_j2:
            a_pl = add(a_pl, j2_acc(rl, kz, pr.c_j2))
            j_pl = add(j_pl, j2_jerk(rl, vl, kz, pr.c_j2))
        if sw.use_j3:
            a_pl = add(a_pl, j3_acc(rl, kz, pr.c_j3))
            j_pl = add(j_pl, j3_jerk(rl, vl, kz, pr.c_j3))
        if sw.use_drag:
            a_pl = add(a_pl, ad_l)
            a_tot = add(a_grav, a_pl)
            ud = sub(a_tot, scale(pr.we, cross(kz, vl)))
            un = norm(ul)
            beta = 0.5 * pr.cda_l / pr.m_l
            rhod = -rho_l * (dot(rl, vl) / rn) / H_l
            und = dot(ul, ud) / un
            jd = scale(-beta, add(scale(rhod * un + rho_l * und, ul), scale(rho_l * un, ud)))
            j_pl = add(j_pl, jd)
        if sw.use_srp:  # constant in ECI: no jerk
            a_pl = add(a_pl, srp_acc(pr.p_sun, pr.cra_l, pr.m_l, pr.sun))
    return add(a_grav, a_pl), rn, a_pl, j_pl, fd_l


@njit(cache=_CACHE, inline="always")
def _lvlh_frame(pr, rl, vl, rn, a_pl, j_pl):
    """The :class:`Lvlh` record of the leader at rl, vl (ECI) with |r_l| = rn, perturbing
    acceleration a_pl and its rate j_pl (ECI)."""
    e_r = scale(1.0 / rn, rl)
    hv = cross(rl, vl)
    hn = norm(hv)
    e_h = scale(1.0 / hn, hv)
    e_t = cross(e_h, e_r)
    rd = dot(rl, vl) / rn
    a_r, a_t, a_h = dot(a_pl, e_r), dot(a_pl, e_t), dot(a_pl, e_h)
    wx = rn * a_h / hn
    wz = hn / (rn * rn)
    hd = rn * a_t
    ah_d = dot(j_pl, e_h) - wx * a_t
    wxd = rd * a_h / hn + rn * ah_d / hn - rn * a_h * hd / (hn * hn)
    wzd = a_t / rn - 2.0 * hn * rd / rn**3
    return Lvlh(e_r=e_r, e_t=e_t, e_h=e_h, rn=rn, rd=rd, hn=hn, w=(wx, 0.0, wz),
                wd=(wxd, 0.0, wzd), a_p=(a_r, a_t, a_h), pole=(e_r[2], e_t[2], e_h[2]),
                sun=(dot(e_r, pr.sun), dot(e_t, pr.sun), dot(e_h, pr.sun)))


@njit(cache=_CACHE, inline="always")
def _leader_attitude(pr, sw, q, w_state, rl, fd_l, fr):
    """The leader's :class:`LeaderAttitude` for its state's q_il (4-tuple) and w_l, its ECI
    position rl and drag force fd_l, in the LVLH frame ``fr`` (:class:`Lvlh`)."""
    zero3 = (0.0, 0.0, 0.0)
    if sw.att_mode == L.ATT_LVLH:  # held on LVLH: q_il, w_l unused
        return LeaderAttitude(w=fr.w, alpha=fr.wd,
                              dcm=((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
                              dq=(0.0, 0.0, 0.0, 0.0), dw=zero3)
    I0, I1, I2 = quat_dcm(q[0], q[1], q[2], q[3])  # columns of R^i_lb
    # R^l_lb = R^l_i R^i_lb: column j = (e_r . I_j, e_t . I_j, e_h . I_j)
    e_r, e_t, e_h = fr.e_r, fr.e_t, fr.e_h
    L0 = (dot(e_r, I0), dot(e_t, I0), dot(e_h, I0))
    L1 = (dot(e_r, I1), dot(e_t, I1), dot(e_h, I1))
    L2 = (dot(e_r, I2), dot(e_t, I2), dot(e_h, I2))
    if sw.att_mode == L.ATT_INERTIAL:  # held inertially
        wlb = zero3
        alpha = zero3
    else:  # rigid body
        wlb = w_state
        tau_l = zero3
        if sw.use_gg:
            rb = rows(I0, I1, I2, rl)
            tau_l = add(tau_l, scale(3.0 * pr.mu / fr.rn**5, cross(rb, mv(pr.j_l, rb))))
        if sw.use_dtq and sw.use_drag:
            fb = rows(I0, I1, I2, fd_l)
            tau_l = add(tau_l, cross(pr.cp_l, fb))
        hl = mv(pr.j_l, wlb)
        alpha = mv(pr.jinv_l, add(scale(-1.0, cross(wlb, hl)), tau_l))
    return LeaderAttitude(w=wlb, alpha=alpha, dcm=(L0, L1, L2),
                          dq=quat_rate(q[0], q[1], q[2], q[3], wlb), dw=alpha)


@njit(cache=_CACHE, inline="always")
def _relative_translation(pr, sw, fr, p, pv, force, F):
    """The follower's relative translation in LVLH for its relative state p, pv (LVLH) under
    the input ``force`` (LVLH, or follower body axes with ``sw.body_force``), in the leader's
    frame ``fr`` (:class:`Lvlh`); F: the columns of R^l_fb (follower body -> LVLH). Returns
    p_ddot and the :class:`Follower` record."""
    mu, m_f, rn = pr.mu, pr.m_f, fr.rn
    rho = (rn + p[0], p[1], p[2])
    rf = norm(rho)
    acc = scale(-mu / rf**3, rho)
    acc = (acc[0] + mu / (rn * rn), acc[1], acc[2])
    fd_f = (0.0, 0.0, 0.0)
    if sw.use_j2:
        acc = add(acc, j2_acc(rho, fr.pole, pr.c_j2))
    if sw.use_j3:
        acc = add(acc, j3_acc(rho, fr.pole, pr.c_j3))
    if sw.use_drag:
        vf = add(add((fr.rd, fr.hn / rn, 0.0), pv), cross(fr.w, p))
        uf = sub(vf, scale(pr.we, cross(fr.pole, rho)))
        rho_f, _ = _density(rf - pr.re)
        ad_f = drag_acc(rho_f, uf, 0.5 * pr.cda_f / m_f)
        acc = add(acc, ad_f)
        fd_f = scale(m_f, ad_f)
    if sw.use_srp:
        acc = add(acc, srp_acc(pr.p_sun, pr.cra_f, m_f, fr.sun))
    if sw.free:
        acc = sub(acc, fr.a_p)
    if sw.body_force:
        force = cols(F[0], F[1], F[2], force)
    acc = add(acc, scale(1.0 / m_f, force))
    acc = sub(acc, scale(2.0, cross(fr.w, pv)))
    acc = sub(acc, cross(fr.wd, p))
    acc = sub(acc, cross(fr.w, cross(fr.w, p)))
    return acc, Follower(rho=rho, r=rf, drag=fd_f)


@njit(cache=_CACHE, inline="always")
def _relative_rotation(pr, sw, wr, tau, fol, la, C, F):
    """The relative angular acceleration (follower body axes) for the relative rate wr under the
    input torque ``tau`` (follower body axes), the :class:`Follower` ``fol`` and the
    :class:`LeaderAttitude` ``la``; C: the columns of R_r (follower body -> leader body), F:
    those of R^l_fb."""
    C0, C1, C2 = C
    F0, F1, F2 = F
    b = rows(C0, C1, C2, la.w)  # R_r^T w_l
    wf = add(wr, b)
    if sw.use_gg:
        rb = rows(F0, F1, F2, fol.rho)  # R^fb_l rho
        tau = add(tau, scale(3.0 * pr.mu / fol.r**5, cross(rb, mv(pr.j_f, rb))))
    if sw.use_dtq and sw.use_drag:
        tau = add(tau, cross(pr.cp_f, rows(F0, F1, F2, fol.drag)))
    hf = mv(pr.j_f, wf)
    wfd = mv(pr.jinv_f, sub(tau, cross(wf, hf)))
    return sub(add(wfd, cross(wr, b)), rows(C0, C1, C2, la.alpha))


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
    pr, sw = _record(prm), _switches(prm)
    rl, vl = _vec(x, L.R_L.start), _vec(x, L.V_L.start)
    o, a = L.Q_L.start, L.Q_R.start
    q_l, q_r = (x[o], x[o + 1], x[o + 2], x[o + 3]), (x[a], x[a + 1], x[a + 2], x[a + 3])
    w_l, wr = _vec(x, L.W_L.start), _vec(x, L.W_R.start)
    p, pv = _vec(x, L.P.start), _vec(x, L.V.start)

    a_l, rn, a_pl, j_pl, fd_l = _leader_orbit(pr, sw, rl, vl)
    fr = _lvlh_frame(pr, rl, vl, rn, a_pl, j_pl)
    la = _leader_attitude(pr, sw, q_l, w_l, rl, fd_l, fr)
    # relative attitude: R_r = R^lb_fb (columns), R^l_fb = R^l_lb R_r
    C = quat_dcm(q_r[0], q_r[1], q_r[2], q_r[3])
    L0, L1, L2 = la.dcm
    F = (cols(L0, L1, L2, C[0]), cols(L0, L1, L2, C[1]), cols(L0, L1, L2, C[2]))
    acc, fol = _relative_translation(pr, sw, fr, p, pv, (u[0], u[1], u[2]), F)
    wrd = _relative_rotation(pr, sw, wr, (u[3], u[4], u[5]), fol, la, C, F)

    _put3(dx, L.R_L.start, vl)
    _put3(dx, L.V_L.start, a_l)
    _put4(dx, L.Q_L.start, la.dq)
    _put3(dx, L.W_L.start, la.dw)
    _put3(dx, L.P.start, pv)
    _put3(dx, L.V.start, acc)
    _put4(dx, L.Q_R.start, quat_rate(q_r[0], q_r[1], q_r[2], q_r[3], wr))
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


#: Work rows of one RK4 row: x, xt, k1, k2, k3, k4 (the ``w`` of :func:`rk4_row`).
WORK_ROWS = 6


@njit(cache=_CACHE, inline="always")
def _rk4_into(X0, U, P, i, h, substeps, X, work):
    """:func:`rk4_row` with its work rows as a tuple of six (STATE_SIZE,) arrays."""
    x, xt, k1, k2, k3, k4 = work
    m = X0.shape[1]
    x[:] = X0[i]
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
    X[i, :] = x


@njit(cache=_CACHE, inline="always")
def rk4_row(X0, U, P, i, h, substeps, X, w):
    """Row i of :func:`rk4_batch`: X[i] = X0[i] advanced by ``substeps`` classical RK4 steps of
    ``h`` [s] under U[i] (held), with params P[i] (P[0] when P has one row), the quaternions
    renormalised after each substep. ``w`` (WORK_ROWS, STATE_SIZE) is the caller's work array
    (rows x, xt, k1, k2, k3, k4: allocated once per batch or chunk, not per row); X may be X0.
    Inlined into the caller, so that a compiled step can follow it with its own per-row work."""
    _rk4_into(X0, U, P, i, h, substeps, X, (w[0], w[1], w[2], w[3], w[4], w[5]))


@njit(cache=_CACHE)
def _rk4_serial(X, U, P, dt, substeps, out):
    w = np.empty((WORK_ROWS, X.shape[1]))
    for i in range(X.shape[0]):
        rk4_row(X, U, P, i, dt / substeps, substeps, out, w)


#: Rows per parallel chunk (each chunk allocates its work array once).
_CHUNK = 16


@njit(cache=_CACHE, parallel=True)
def _rk4_parallel(X, U, P, dt, substeps, out):
    n, m = X.shape
    for c in prange((n + _CHUNK - 1) // _CHUNK):
        w = np.empty((WORK_ROWS, m))
        for i in range(c * _CHUNK, min(n, (c + 1) * _CHUNK)):
            rk4_row(X, U, P, i, dt / substeps, substeps, out, w)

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
