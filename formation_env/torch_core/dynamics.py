"""The 6-DOF derivative and fixed-step RK4 in torch, batched over envs: a line-by-line port of
:mod:`formation_env.dynamics.kernel` (the same blocks, the same operation order; the
accelerations of :mod:`formation_env.dynamics.accelerations`), so that float64 results equal
the numba kernel's to rounding (the tests hold them within 1e-12 relative).

The state travels as a (26, n) tensor (row j: the state's entry j for every env,
:mod:`formation_env.dynamics.layout`), vectors as (3, n) blocks of it. The switches of the model
(J2, J3, drag, SRP, gravity gradient, drag torque, leader mode, force frame) are Python values
of :class:`formation_env.torch_core.params.TorchParams`: one model shared by every env, so the
branches are taken once per batch, not per env. The leader's attitude is held on LVLH (the
configs' only mode today; ``scenario.leader_attitude`` ``inertial`` and ``rigid`` are refused
by :func:`formation_env.torch_core.params.make`).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from formation_env.dynamics import layout as L
from formation_env.torch_core.algebra import (
    Powers,
    cols,
    cross,
    dot,
    ipow,
    quat_dcm,
    quat_rate,
    roots,
    rows,
    sqrt,
)

_RL, _VL, _QL, _WL = L.R_L.start, L.V_L.start, L.Q_L.start, L.W_L.start
_P, _V, _QR, _WR = L.P.start, L.V.start, L.Q_R.start, L.W_R.start


class Where(NamedTuple):
    """A position r (3, n) and what the zonal terms read of it, each computed once (the kernel
    recomputes them: the same bits): rn = |r|, pw its integer powers (:class:`Powers`),
    z = k . r for the pole k; for the jerks v, rd = r . v / rn, zd = k . v (None without)."""

    r: torch.Tensor
    k: torch.Tensor
    rn: torch.Tensor
    pw: Powers
    z: torch.Tensor
    v: torch.Tensor | None = None
    rd: torch.Tensor | None = None
    zd: torch.Tensor | None = None


def j2_acc(w: Where, c):
    """J2 acceleration at w.r, pole w.k (unit, same axes), c = 3/2 mu J2 R_E^2."""
    z = w.z
    f = torch.div(-c, w.pw(5))
    g = 1.0 - 5.0 * z * z / w.pw(2)
    return f * (g * w.r + 2.0 * z * w.k)


def j2_jerk(w: Where, c):
    """Time derivative of the J2 acceleration along (r, v), pole k fixed in these axes."""
    z, zd, rd, pw = w.z, w.zd, w.rd, w.pw
    f = pw(-5) - 5.0 * z * z * pw(-7)
    fd = -5.0 * pw(-6) * rd - 5.0 * (2.0 * z * zd * pw(-7) - 7.0 * z * z * pw(-8) * rd)
    gd = 2.0 * zd * pw(-5) - 10.0 * z * pw(-6) * rd
    return -c * (fd * w.r + f * w.v + gd * w.k)


def j3_acc(w: Where, c):
    """J3 acceleration at w.r, pole w.k, c = 5/2 mu J3 R_E^3 (the kernel's component form)."""
    z, r2 = w.z, w.pw(2)
    f = torch.div(-c, w.pw(7))
    g = 3.0 * z - 7.0 * z * z * z / r2
    h = 3.0 * z * z - 0.6 * r2
    return f * (g * w.r + h * w.k)


def j3_jerk(w: Where, c):
    """Time derivative of the J3 acceleration along (r, v), pole k fixed in these axes."""
    z, zd, rd, pw = w.z, w.zd, w.rd, w.pw
    z3 = ipow(z, 3)
    A = 3.0 * z * pw(-7) - 7.0 * z3 * pw(-9)
    Ad = 3.0 * zd * pw(-7) - 21.0 * z * pw(-8) * rd - 21.0 * z * z * zd * pw(-9) \
        + 63.0 * z3 * pw(-10) * rd
    Bd = 6.0 * z * zd * pw(-7) - 21.0 * z * z * pw(-8) * rd + 3.0 * pw(-6) * rd
    return -c * (Ad * w.r + A * w.v + Bd * w.k)


def drag_acc(rho_atm, u, un, beta):
    """Drag acceleration for the air-relative velocity u (|u| = un); beta = C_d A / (2 m)."""
    return (-beta * rho_atm * un) * u


def _leader_orbit(pr, rl, vl):
    """The leader's ECI translation: (dv_l/dt, a_pl, j_pl, its :class:`Where`, h = r_l x v_l,
    |h|) as the kernel's ``_leader_orbit`` (the norms in one :func:`roots` call)."""
    kz = pr.kz
    hv = cross(rl, vl)
    if pr.use_drag:
        ul = vl - pr.we * cross(kz, rl)
        rn, hn, un = roots(dot(rl, rl), dot(hv, hv), dot(ul, ul))
    else:
        rn, hn = roots(dot(rl, rl), dot(hv, hv))
    pw = Powers(rn)
    w = Where(rl, kz, rn, pw, dot(kz, rl), vl, dot(rl, vl) / rn, dot(kz, vl))
    a_grav = torch.div(-pr.mu, pw(3)) * rl
    a_pl = j_pl = torch.zeros_like(rl)
    if pr.use_drag:
        rho_l, H_l = pr.atmosphere.density(rn - pr.re)
        beta = 0.5 * pr.cda_l / pr.m_l
        ad_l = drag_acc(rho_l, ul, un, beta)
    if pr.free:
        if pr.use_j2:
            a_pl = a_pl + j2_acc(w, pr.c_j2)
            j_pl = j_pl + j2_jerk(w, pr.c_j2)
        if pr.use_j3:
            a_pl = a_pl + j3_acc(w, pr.c_j3)
            j_pl = j_pl + j3_jerk(w, pr.c_j3)
        if pr.use_drag:
            a_pl = a_pl + ad_l
            ud = (a_grav + a_pl) - pr.we * cross(kz, vl)
            rhod = -rho_l * w.rd / H_l
            und = dot(ul, ud) / un
            j_pl = j_pl + (-beta) * ((rhod * un + rho_l * und) * ul + (rho_l * un) * ud)
        if pr.use_srp:
            a_pl = a_pl + (-pr.p_sun * pr.cra_l / pr.m_l) * pr.sun
    return a_grav + a_pl, a_pl, j_pl, w, hv, hn


def _lvlh_frame(pr, w: Where, hv, hn, a_pl, j_pl):
    """The leader's LVLH frame (a dict of the kernel's :class:`Lvlh` fields)."""
    rn, rd = w.rn, w.rd
    e_r = torch.div(1.0, rn) * w.r
    e_h = torch.div(1.0, hn) * hv
    e_t = cross(e_h, e_r)
    axes = torch.stack([e_r, e_t, e_h])  # rows: the LVLH axes in ECI
    a_r, a_t, a_h = rows(axes, a_pl).unbind(0)
    wx = rn * a_h / hn
    wz = hn / w.pw(2)
    hd = rn * a_t
    ah_d = dot(j_pl, e_h) - wx * a_t
    wxd = rd * a_h / hn + rn * ah_d / hn - rn * a_h * hd / (hn * hn)
    wzd = a_t / rn - 2.0 * hn * rd / w.pw(3)
    z = torch.zeros_like(rn)
    return dict(rn=rn, rd=rd, hn=hn, w=torch.stack([wx, z, wz]), wd=torch.stack([wxd, z, wzd]),
                a_p=torch.stack([a_r, a_t, a_h]), pole=axes[:, 2], sun=rows(axes, pr.sun))


def _relative_translation(pr, fr, p, pv, force, F):
    """p_ddot (3, n) of the relative state p, pv under ``force`` (LVLH, or body axes), and the
    follower's (rho, the powers of |rho|, drag force) for its torques; F: the columns of
    R^l_fb."""
    mu, m_f, rn = pr.mu, pr.m_f, fr["rn"]
    w, pole = fr["w"], fr["pole"]
    rho = torch.stack([rn + p[0], p[1], p[2]])
    if pr.use_drag:
        base = torch.stack([fr["rd"], fr["hn"] / rn, torch.zeros_like(rn)])
        uf = ((base + pv) + cross(w, p)) - pr.we * cross(pole, rho)
        rf, uf_n = roots(dot(rho, rho), dot(uf, uf))
    else:
        rf = sqrt(dot(rho, rho))
    pw = Powers(rf)
    acc = torch.div(-mu, pw(3)) * rho
    acc = torch.stack([acc[0] + torch.div(mu, rn * rn), acc[1], acc[2]])
    here = Where(rho, pole, rf, pw, dot(pole, rho))
    fd_f = None
    if pr.use_j2:
        acc = acc + j2_acc(here, pr.c_j2)
    if pr.use_j3:
        acc = acc + j3_acc(here, pr.c_j3)
    if pr.use_drag:
        rho_f, _ = pr.atmosphere.density(rf - pr.re)
        ad_f = drag_acc(rho_f, uf, uf_n, 0.5 * pr.cda_f / m_f)
        acc = acc + ad_f
        fd_f = m_f * ad_f
    if pr.use_srp:
        acc = acc + (-pr.p_sun * pr.cra_f / m_f) * fr["sun"]
    if pr.free:
        acc = acc - fr["a_p"]
    if pr.body_force:
        force = cols(F, force)
    acc = acc + (1.0 / m_f) * force
    acc = acc - 2.0 * cross(w, pv)
    acc = acc - cross(fr["wd"], p)
    acc = acc - cross(w, cross(w, p))
    return acc, (rho, pw, fd_f)


def _relative_rotation(pr, wr, tau, fol, w_l, alpha, C, F):
    """The relative angular acceleration (3, n) (follower body axes) under the torque tau."""
    rho, pw, fd_f = fol
    b = rows(C, w_l)  # R_r^T w_l
    wf = wr + b
    if pr.use_gg:
        rb = rows(F, rho)
        tau = tau + torch.div(3.0 * pr.mu, pw(5)) * cross(rb, rows(pr.j_f, rb))
    if pr.use_dtq and pr.use_drag:
        tau = tau + cross(pr.cp_f, rows(F, fd_f))
    hf = rows(pr.j_f, wf)
    wfd = rows(pr.jinv_f, tau - cross(wf, hf))
    return (wfd + cross(wr, b)) - rows(C, alpha)


def derivative(x, u, pr):
    """dx/dt (26, n) of the states x (26, n) under the inputs u (6, n) [N, N m]."""
    rl, vl = x[_RL:_RL + 3], x[_VL:_VL + 3]
    p, pv = x[_P:_P + 3], x[_V:_V + 3]
    q_r, wr = x[_QR:_QR + 4], x[_WR:_WR + 3]
    a_l, a_pl, j_pl, where, hv, hn = _leader_orbit(pr, rl, vl)
    fr = _lvlh_frame(pr, where, hv, hn, a_pl, j_pl)
    # the leader held on LVLH: its body frame is the LVLH frame (R^l_lb = I, so R^l_fb = R_r)
    C = quat_dcm(q_r)
    acc, fol = _relative_translation(pr, fr, p, pv, u[0:3], C)
    wrd = _relative_rotation(pr, wr, u[3:6], fol, fr["w"], fr["wd"], C, C)
    z4 = torch.zeros_like(x[_QL:_QL + 4])
    return torch.cat([vl, a_l, z4, torch.zeros_like(vl), pv, acc, quat_rate(q_r, wr), wrd])


def _normalize_quats(x):
    """The state x (26, n) with both quaternions divided by their norms (the kernel's order)."""
    ql, qr = x[_QL:_QL + 4], x[_QR:_QR + 4]
    nl = sqrt(ql[0] * ql[0] + ql[1] * ql[1] + ql[2] * ql[2] + ql[3] * ql[3])
    nr = sqrt(qr[0] * qr[0] + qr[1] * qr[1] + qr[2] * qr[2] + qr[3] * qr[3])
    return torch.cat([x[:_QL], ql / nl, x[_QL + 4:_QR], qr / nr, x[_QR + 4:]])


def rk4(x0, u, pr, h: float, substeps: int):
    """``substeps`` classical RK4 steps of h [s] from x0 (26, n) under u (6, n) (held), the
    quaternions renormalised after each substep (:func:`formation_env.dynamics.kernel.rk4_row`)."""
    x = x0
    for _ in range(substeps):
        k1 = derivative(x, u, pr)
        k2 = derivative(x + 0.5 * h * k1, u, pr)
        k3 = derivative(x + 0.5 * h * k2, u, pr)
        k4 = derivative(x + h * k3, u, pr)
        x = _normalize_quats(x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
    return x
