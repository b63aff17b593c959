"""The guidance law: the commanded velocity ``v_c = -sat(k_p e_p, v_max)`` of a position error
e_p and the commanded rate ``w_c = -sat(k_q phi, w_max)`` of an attitude error phi (a rotation
vector, |phi| = theta), ``sat(z, m)`` scaling z down to norm m where it is longer. Written as an
effective gain: ``v_c = -g' e`` with ``g' = k`` where ``k |e| <= m``, else ``m / |e|``.

* :func:`guidance_gain` -- g' of one error norm (scalars; compiled code inlines it);
* :func:`guidance_error` -- ``v - v_c = v + g' e`` of 3-tuples (the reward's and the
  observation's guidance errors);
* :func:`guidance_gains` -- the numba ufunc of :func:`guidance_gain` for arrays;
  :func:`guidance_command` -- ``v_c`` (..., 3) of errors (..., 3) for array code.

The default gains and limits are ``reward.guidance_*`` of :mod:`formation_env.config` (read by
:mod:`agents.controllers` and :mod:`agents.goal` as their defaults).

Callers: :mod:`formation_env.task.formation` (``evaluate_one``, ``observe_one``:
:func:`guidance_error`),
:mod:`formation_env.multi.formation` (``guidance_error``: :func:`guidance_gains`),
:mod:`agents.controllers` (``PDPlusController``: :func:`guidance_command`); the torch copy in
:class:`agents.goal.GoalFeaturesExtractor` is tested equal to it (``tests/task``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, vectorize


@njit(cache=True, inline="always")
def guidance_gain(gain, limit, size):
    """The effective gain g' of ``-sat(gain e, limit) = -g' e`` for an error of norm ``size``:
    ``gain``, or ``limit / size`` where ``gain size > limit`` (saturated)."""
    if gain * size > limit:
        return limit / size
    return gain


@njit(cache=True, inline="always")
def guidance_error(v, gain, limit, e, size):
    """``v - v_c = v + g' e`` (a 3-tuple) for the command ``v_c = -sat(gain e, limit)``; v, e
    3-tuples (or arrays of 3), ``size`` = |e|."""
    g = guidance_gain(gain, limit, size)
    return v[0] + g * e[0], v[1] + g * e[1], v[2] + g * e[2]


@vectorize(cache=True)
def _guidance_gains(gain, limit, size):
    return guidance_gain(gain, limit, size)


def guidance_gains(gain, limit, size):
    """:func:`guidance_gain` elementwise (a numba ufunc: broadcasts its arguments). The compiled
    loop may divide before it selects (``limit / 0`` where ``size`` is 0 and not selected): the
    floating-point flags of that are not warned about."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _guidance_gains(gain, limit, size)


def guidance_command(e, gain, limit):
    """``v_c = -sat(gain e, limit)`` (..., 3) of errors e (..., 3) (:func:`guidance_gain` of
    each row's norm)."""
    e = np.asarray(e, dtype=float)
    return -guidance_gains(gain, limit, np.linalg.norm(e, axis=-1))[..., None] * e
