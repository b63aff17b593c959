"""Compiled building blocks of a task's evaluation: what any task's reward, termination and
observation read of a state, and the writers of its observation features.

* :func:`restore_nonfinite` -- a state with a non-finite entry replaced by the one before the
  step (the step then terminates);
* :func:`target_row`, :func:`attitude_error` (error quaternion, angle, rotation vector),
  :func:`canonical` (q ~ -q), :func:`norm3`, :func:`leader_phase` (the orbital phase);
* :func:`clamp`, :func:`put_clipped`, :func:`put_tanh`, :func:`put4` -- a coarse (scaled and
  clipped), fine (tanh) or unit feature written into an observation row.

All numba ``@njit(cache=True, inline="always")`` functions of scalars, tuples and rows, inlined
by the task modules (:mod:`formation_env.task.formation`) into the compiled step of
:mod:`formation_env.stepping`. States are laid out as :mod:`formation_env.dynamics.layout`;
targets (n, 7) are [p_d (m, LVLH), q_d (scalar first)].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from formation_env.dynamics import layout as L
from formation_env.dynamics.orbit import orbital_phase

_NX = L.STATE_SIZE
_RL, _VL, _QR = L.R_L.start, L.V_L.start, L.Q_R.start


@njit(cache=True, inline="always")
def clamp(v, c):
    """v limited to [-c, c]."""
    return c if v > c else (-c if v < -c else v)


@njit(cache=True, inline="always")
def restore_nonfinite(x, X0, i):
    """Replace a state x with a non-finite entry by X0[i] (in place); return whether x was
    finite."""
    for j in range(_NX):
        if not np.isfinite(x[j]):
            for k in range(_NX):
                x[k] = X0[i, k]
            return False
    return True


@njit(cache=True, inline="always")
def canonical(e0, e1, e2, e3):
    """q ~ -q: the scalar part made non-negative, ties (eta = 0) broken on the vector part."""
    if e0 < 0.0 or (e0 == 0.0 and (e1 < 0.0 or (e1 == 0.0 and (
            e2 < 0.0 or (e2 == 0.0 and e3 < 0.0))))):
        return -e0, -e1, -e2, -e3
    return e0, e1, e2, e3


@njit(cache=True, inline="always")
def attitude_error(x, t):
    """q_e = conj(q_d) (x) q_r (follower body relative to the desired body, canonical, unit),
    its angle theta [rad] and rotation vector phi [rad]."""
    a0, a1, a2, a3 = t[3], -t[4], -t[5], -t[6]
    b0, b1, b2, b3 = x[_QR], x[_QR + 1], x[_QR + 2], x[_QR + 3]
    e0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    e1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    e2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    e3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    e0, e1, e2, e3 = canonical(e0, e1, e2, e3)
    nq = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)
    e0, e1, e2, e3 = e0 / nq, e1 / nq, e2 / nq, e3 / nq
    s = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    theta = 2.0 * math.atan2(s, e0)
    k = theta / s if s > 1e-12 else 2.0 / e0
    return (e0, e1, e2, e3), theta, (k * e1, k * e2, k * e3)


@njit(cache=True, inline="always")
def norm3(m):
    """|m| of a 3-tuple (or array of 3)."""
    return math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])


@njit(cache=True, inline="always")
def target_row(T, i):
    """Row i of the targets T (n, 7) as a 7-tuple (read in place: a view per row costs numba a
    reference count)."""
    return (T[i, 0], T[i, 1], T[i, 2], T[i, 3], T[i, 4], T[i, 5], T[i, 6])


@njit(cache=True, inline="always")
def leader_phase(x, mu):
    """:func:`formation_env.dynamics.orbit.orbital_phase` of the leader's state in x."""
    return orbital_phase(x[_RL], x[_RL + 1], x[_RL + 2], x[_VL], x[_VL + 1], x[_VL + 2], mu)


@njit(cache=True, inline="always")
def put_clipped(o, off, v, scale, clip):
    """o[off:off+3] = v / scale, clipped to +-clip (a coarse feature)."""
    o[off] = clamp(v[0] / scale, clip)
    o[off + 1] = clamp(v[1] / scale, clip)
    o[off + 2] = clamp(v[2] / scale, clip)


@njit(cache=True, inline="always")
def put_tanh(o, off, v, scale):
    """o[off:off+3] = tanh(v / scale) (a fine feature)."""
    o[off] = math.tanh(v[0] / scale)
    o[off + 1] = math.tanh(v[1] / scale)
    o[off + 2] = math.tanh(v[2] / scale)


@njit(cache=True, inline="always")
def put4(o, off, q):
    """o[off:off+4] = q (a 4-tuple)."""
    o[off], o[off + 1], o[off + 2], o[off + 3] = q
