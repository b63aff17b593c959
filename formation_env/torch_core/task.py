"""The default task's evaluation in torch, batched: reward terms, termination, success, the
per-step record and the observation of every env after a step -- a port of
:func:`formation_env.task.formation.evaluate_one` and its building blocks
(:mod:`formation_env.task.features`, :mod:`~formation_env.task.guidance`,
:mod:`~formation_env.task.terminal`, :func:`formation_env.dynamics.orbit.orbital_phase`) in
their operation order, the branches of one env as masks over the batch.

States are (26, n) tensors (:mod:`formation_env.torch_core.dynamics`), targets (7, n), the
applied commands (6, n); the outputs are env-major, as the numpy core's: the observation
(n, obs_dim) in float32 (the numpy core's dtype: computed in the core's dtype, then rounded),
the record (n, RECORD_SIZE) in the core's dtype.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from formation_env.dynamics import layout as L
from formation_env.task.formation import COLLISION, ESCAPE, NONFINITE, TUMBLING, K
from formation_env.torch_core.algebra import sqrt

_P, _V, _QR, _WR = L.P.start, L.V.start, L.Q_R.start, L.W_R.start
_RL, _VL = L.R_L.start, L.V_L.start
_RAD2DEG = 180.0 / math.pi


class Evaluation(NamedTuple):
    """What :func:`evaluate` returns for n envs: x (26, n) the states (a non-finite one
    replaced by the state before the step); obs (n, obs_dim) float32; rec (n, RECORD_SIZE);
    reason (n,) int64 bit flags; success (n,) bool; held (n,) int64; delta_v (n,); steps (n,)
    int64 the steps since the reset."""

    x: torch.Tensor
    obs: torch.Tensor
    rec: torch.Tensor
    reason: torch.Tensor
    success: torch.Tensor
    held: torch.Tensor
    delta_v: torch.Tensor
    steps: torch.Tensor


def _norm_rows(a, b, c):
    return sqrt(a * a + b * b + c * c)


def _canonical(e):
    """q ~ -q of quaternions e (4, n): the scalar part non-negative, ties broken on the vector
    part (:func:`formation_env.task.features.canonical`)."""
    e0, e1, e2, e3 = e[0], e[1], e[2], e[3]
    flip = (e0 < 0.0) | ((e0 == 0.0) & ((e1 < 0.0) | ((e1 == 0.0) & (
        (e2 < 0.0) | ((e2 == 0.0) & (e3 < 0.0))))))
    return torch.where(flip, -e, e)


def attitude_error(x, t):
    """``(q_e (4, n), theta (n,), phi (3, n))``: conj(q_d) (x) q_r, canonical and unit, its
    angle [rad] and rotation vector [rad]."""
    a0, a1, a2, a3 = t[3], -t[4], -t[5], -t[6]
    b0, b1, b2, b3 = x[_QR], x[_QR + 1], x[_QR + 2], x[_QR + 3]
    e = torch.stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                     a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                     a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                     a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0])
    e = _canonical(e)
    nq = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3])
    e = e / nq
    s = _norm_rows(e[1], e[2], e[3])
    theta = 2.0 * torch.atan2(s, e[0])
    k = torch.where(s > 1e-12, theta / s, torch.div(2.0, e[0]))
    return e, theta, k * e[1:]


def guidance_error(v, gain, limit, e, size):
    """``v + g' e`` (3, n) for the command ``-sat(gain e, limit)``, size = |e|
    (:func:`formation_env.task.guidance.guidance_error`)."""
    g = torch.where(gain * size > limit, torch.div(limit, size), torch.full_like(size, gain))
    return v + g * e


def orbital_phase(x, mu):
    """(cos nu, sin nu) of the leader's osculating orbit ((1, 0) where |e| <= 1e-9)."""
    rx, ry, rz = x[_RL], x[_RL + 1], x[_RL + 2]
    ux, uy, uz = x[_VL], x[_VL + 1], x[_VL + 2]
    hx, hy, hz = ry * uz - rz * uy, rz * ux - rx * uz, rx * uy - ry * ux
    rn = _norm_rows(rx, ry, rz)
    qx = (uy * hz - uz * hy) / mu - rx / rn
    qy = (uz * hx - ux * hz) / mu - ry / rn
    qz = (ux * hy - uy * hx) / mu - rz / rn
    ecc = _norm_rows(qx, qy, qz)
    hn = _norm_rows(hx, hy, hz)
    cos_nu = (qx * rx + qy * ry + qz * rz) / (ecc * rn)
    cx, cy, cz = qy * rz - qz * ry, qz * rx - qx * rz, qx * ry - qy * rx
    sin_nu = (hx * cx + hy * cy + hz * cz) / (hn * ecc * rn)
    circular = ecc <= 1e-9
    return (torch.where(circular, torch.ones_like(cos_nu), cos_nu),
            torch.where(circular, torch.zeros_like(sin_nu), sin_nu))


def errors(x, t, c):
    """The errors of the states x from the targets t (a dict of
    :class:`formation_env.task.formation.Errors`' fields)."""
    e = x[_P:_P + 3] - t[0:3]
    d = _norm_rows(e[0], e[1], e[2])
    vel = x[_V:_V + 3]
    speed = _norm_rows(vel[0], vel[1], vel[2])
    q_e, theta, phi = attitude_error(x, t)
    w = x[_WR:_WR + 3]
    rate = _norm_rows(w[0], w[1], w[2])
    gv = guidance_error(vel, c[K.K_P], c[K.V_MAX], e, d)
    gw = guidance_error(w, c[K.K_Q], c[K.W_MAX], phi, theta)
    return dict(e=e, d=d, vel=vel, speed=speed, q_e=q_e, theta=theta, phi=phi, w=w, rate=rate,
                gv=gv, gw=gw)


def dense_terms(c, a, err, arrived, within, closing):
    """The dense reward terms (7 tensors (n,), the order of TERM_NAMES without the terminal
    one) and the delta-v increment [m/s] (:func:`formation_env.task.formation.dense_terms`)."""
    d, theta = err["d"], err["theta"]
    zero = torch.zeros_like(d)
    t_pos = torch.where(arrived, -c[K.W_POS] * d / c[K.S_POS], zero)
    t_pk = c[K.KP1] * torch.exp(-d / c[K.SP1]) + c[K.KP2] * torch.exp(-d / c[K.SP2])
    if c[K.HOLD_BONUS] != 0.0:
        t_pk = torch.where(within, t_pk + c[K.HOLD_BONUS], t_pk)
    t_pk = torch.where(arrived, t_pk, zero)
    if c[K.PROGRESS] != 0.0:
        t_pos = t_pos + c[K.PROGRESS] * closing
    gv, gw = err["gv"], err["gw"]
    t_att = -c[K.W_ATT] * theta / math.pi
    t_vel = -c[K.W_VEL] * _norm_rows(gv[0], gv[1], gv[2]) / c[K.S_VEL]
    t_rate = -c[K.W_RATE] * _norm_rows(gw[0], gw[1], gw[2]) / c[K.S_RATE]
    t_ak = c[K.KA1] * torch.exp(-theta / c[K.SA1]) + c[K.KA2] * torch.exp(-theta / c[K.SA2])
    af = _norm_rows(a[0], a[1], a[2])
    at = _norm_rows(a[3], a[4], a[5])
    ddv = c[K.F_SCALE] * af * c[K.DT] / c[K.M_F]
    t_ctrl = -(c[K.W_FORCE] * af + c[K.W_TORQUE] * at)
    if c[K.FUEL_W] != 0.0:
        t_ctrl = t_ctrl - c[K.FUEL_W] * ddv
    return (t_pos, t_att, t_vel, t_rate, t_pk, t_ak, t_ctrl), ddv


def end_code(c, dl, d, rate, finite):
    """The termination bit flags (n,) int64 (:data:`formation_env.task.formation.REASONS`)."""
    code = (dl < c[K.KEEP_OUT]).long() * COLLISION
    code = code | (d > c[K.ESCAPE]).long() * ESCAPE
    code = code | (rate > c[K.MAX_RATE]).long() * TUMBLING
    return code | (~finite).long() * NONFINITE


def _clipped(v, scale, clip):
    return torch.clamp(v / scale, -clip, clip)


def observation(c, err, x, t, steps):
    """The observation (n, obs_dim) float32 of the states x with targets t and errors ``err``
    at ``steps`` steps since the reset, laid out as
    :data:`formation_env.task.formation.OBSERVATION` (the optional groups of c only)."""
    clip = c[K.O_CLIP]
    cos_nu, sin_nu = orbital_phase(x, c[K.MU])
    parts = [_clipped(err["e"], c[K.O_POS], clip), _clipped(err["vel"], c[K.O_VEL], clip),
             err["q_e"], _clipped(err["w"], c[K.O_RATE], clip),
             torch.stack([cos_nu.clamp(-1.0, 1.0), sin_nu.clamp(-1.0, 1.0)]),
             torch.tanh(err["e"] / c[K.F_POS]), torch.tanh(err["vel"] / c[K.F_VEL]),
             torch.tanh(err["phi"] / c[K.F_ANG]), torch.tanh(err["w"] / c[K.F_RATE])]
    if c[K.RANDOMIZE] != 0.0:
        parts += [_clipped(t[0:3], c[K.O_TARGET], clip), _canonical(t[3:7])]
    if c[K.GUIDANCE_OBS] != 0.0:
        gv, gw = err["gv"], err["gw"]
        parts += [_clipped(gv, c[K.O_VEL], clip), _clipped(gw, c[K.O_RATE], clip),
                  torch.tanh(gv / c[K.F_VEL]), torch.tanh(gw / c[K.F_RATE])]
    if c[K.TIME_OBS] != 0.0:
        s = steps.to(x.dtype)
        parts.append(torch.stack([(c[K.T_LIMIT] - s) / c[K.T_LIMIT],
                                  (c[K.ARRIVAL] - s) / c[K.T_LIMIT]]))
    return torch.cat(parts).T.to(torch.float32)


def observe(x, t, steps, c):
    """The observation (n, obs_dim) float32 of states x (26, n) with targets t (7, n) at
    ``steps`` (n,) steps since the reset (a measured state's: no reward, no termination)."""
    return observation(c, errors(x, t, c), x, t, steps)


def _record(terms, dense, t_term, err, dl):
    """The record (n, RECORD_SIZE): reward, the terms, the errors, the distance to the leader."""
    cols = [dense + t_term, *terms, t_term, err["d"], err["speed"], err["theta"] * _RAD2DEG,
            err["rate"] * _RAD2DEG, dl]
    return torch.stack(cols, dim=1)


def evaluate(x0, x, a, t, held, delta_v, steps0, c, first: bool) -> Evaluation:
    """Every env after a step from x0 to x (26, n) under the applied commands a (6, n), targets
    t (7, n), counters held, delta_v, steps0 (n,) before it; ``first``: a reset (no
    termination reward, counters zeroed) -- :func:`formation_env.task.formation.evaluate_one`."""
    finite = torch.isfinite(x).all(dim=0)
    x = torch.where(finite, x, x0)
    err = errors(x, t, c)
    steps = torch.zeros_like(steps0) if first else steps0 + 1
    d = err["d"]
    within = (d <= c[K.TOL_P]) & (err["speed"] <= c[K.TOL_V]) & (err["theta"] <= c[K.TOL_A]) \
        & (err["rate"] <= c[K.TOL_W])
    closing = None
    if c[K.PROGRESS] != 0.0:
        e0 = x0[_P:_P + 3] - t[0:3]
        closing = sqrt(e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]) - d
    terms, ddv = dense_terms(c, a, err, steps >= c[K.ARRIVAL], within, closing)
    dense = terms[0] + terms[1] + terms[2] + terms[3] + terms[4] + terms[5] + terms[6]
    dl = _norm_rows(x[_P], x[_P + 1], x[_P + 2])
    code = end_code(c, dl, d, err["rate"], finite)
    if first:
        t_term = torch.zeros_like(dense)
        h = torch.zeros_like(held)
        dv = torch.zeros_like(delta_v)
    else:
        penalty = (torch.clamp(dense, max=0.0) - c[K.R_MAX]) / (1.0 - c[K.GAMMA])
        t_term = torch.where(code != 0, penalty, torch.zeros_like(dense))
        h = torch.where(within, held + 1, torch.zeros_like(held))
        dv = delta_v + ddv
    rec = _record(terms, dense, t_term, err, dl)
    obs = observation(c, err, x, t, steps)
    return Evaluation(x, obs, rec, code, (h >= c[K.HOLD_STEPS]) & (code == 0), h, dv, steps)
