"""3-vector, 3x3-matrix and quaternion algebra on tuples of floats, for the compiled kernel.

Vectors are 3-tuples, matrices either three 3-tuples (rows or columns) or one row-major 9-tuple,
quaternions four scalars (scalar first). Every function is compiled with ``inline="always"``:
numba inlines it into the calling kernel, where the tuples live in registers and nothing is
allocated (see :mod:`formation_env.dynamics.kernel`).

An edit here recompiles the functions that inline these (:mod:`.compile_cache` keys the cache
entries on all the package's numba sources).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_CACHE = True


@njit(cache=_CACHE, inline="always")
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=_CACHE, inline="always")
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=_CACHE, inline="always")
def scale(k, a):
    return (k * a[0], k * a[1], k * a[2])


@njit(cache=_CACHE, inline="always")
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=_CACHE, inline="always")
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=_CACHE, inline="always")
def norm(a):
    return np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@njit(cache=_CACHE, inline="always")
def rows(c0, c1, c2, a):
    """M a for the matrix with rows c0, c1, c2."""
    return (dot(c0, a), dot(c1, a), dot(c2, a))


@njit(cache=_CACHE, inline="always")
def cols(c0, c1, c2, a):
    """M a for the matrix with columns c0, c1, c2."""
    return (
        c0[0] * a[0] + c1[0] * a[1] + c2[0] * a[2],
        c0[1] * a[0] + c1[1] * a[1] + c2[1] * a[2],
        c0[2] * a[0] + c1[2] * a[1] + c2[2] * a[2],
    )


@njit(cache=_CACHE, inline="always")
def mv(m, a):
    """(3, 3) row-major matrix m (a 9-tuple) times a."""
    return (
        m[0] * a[0] + m[1] * a[1] + m[2] * a[2],
        m[3] * a[0] + m[4] * a[1] + m[5] * a[2],
        m[6] * a[0] + m[7] * a[1] + m[8] * a[2],
    )


@njit(cache=_CACHE, inline="always")
def quat_dcm(q0, q1, q2, q3):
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


@njit(cache=_CACHE, inline="always")
def quat_rate(q0, q1, q2, q3, w):
    """1/2 q (x) (0, w), a 4-tuple: the rate of q for the body rate w (body axes)."""
    return (
        0.5 * (-q1 * w[0] - q2 * w[1] - q3 * w[2]),
        0.5 * (q0 * w[0] + q2 * w[2] - q3 * w[1]),
        0.5 * (q0 * w[1] + q3 * w[0] - q1 * w[2]),
        0.5 * (q0 * w[2] + q1 * w[1] - q2 * w[0]),
    )
