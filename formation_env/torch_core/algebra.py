"""Batched 3-vector, matrix and quaternion algebra in torch, in the numba kernel's operation
order (:mod:`formation_env.dynamics.vec3`), so that float64 results match it to rounding.

Layouts: a vector is a (3, n) tensor (a constant one (3, 1), broadcast); a scalar an (n,)
tensor or a Python float; a matrix a (3, 3, n) tensor ``M`` whose ``M[j]`` is its j-th column
(:func:`cols`) or its j-th row (:func:`rows`), as the kernel's three 3-tuples are. Every
operation is elementwise on the batch, in the kernel's order of additions and products (a dot
product is ``(a0 b0 + a1 b1) + a2 b2``, never a reduction that may reorder it).

* :func:`sqrt` -- the correctly rounded square root (torch's CPU one is not, in float64);
* :func:`ipow` -- ``x ** k`` for an integer literal k as numba lowers it (square and multiply,
  then ``1 / r`` for k < 0), not ``std::pow``;
* :func:`dot`, :func:`cross`, :func:`norm`, :func:`rows`, :func:`cols`, :func:`quat_dcm`,
  :func:`quat_rate`, :func:`vec` (stack scalars into a vector);
* :func:`density` -- Vallado's piecewise-exponential atmosphere
  (:mod:`formation_env.dynamics.atmosphere`) on a tensor of altitudes.
"""

from __future__ import annotations

import torch

from formation_env.dynamics.atmosphere import H0, RHO0, SCALE


def ipow(x, k: int):
    """``x ** k`` for an int k as numba's static power lowers it: ``r = x`` for the first set
    bit, then ``r *= x^(2^j)`` for each further set bit (squaring x along), ``1 / r`` for k < 0.
    (A float over a tensor is written ``torch.div(c, t)`` throughout: ``c / t`` is
    ``t.reciprocal() * c`` in torch, which rounds twice.)"""
    e = abs(int(k))
    if e == 0:
        return torch.ones_like(x) if torch.is_tensor(x) else 1.0
    res = None
    val = x
    while e:
        if e & 1:
            res = val if res is None else res * val
        e >>= 1
        if e:
            val = val * val
    return torch.div(1.0, res) if k < 0 else res


#: Veltkamp's splitting constant of float64, 2^27 + 1.
_SPLIT = 134217729.0


def sqrt(x):
    """The correctly rounded square root of a tensor, as numba's (IEEE) ``sqrt``: on CPU in
    float64 torch's ``sqrt`` is MKL's (measured: 1.4 % of random arguments 1 ulp off), so its
    result s gets one exact Newton correction ``s + (x - s^2) / (2 s)`` with x - s^2 computed
    exactly (Dekker's product); elsewhere (CUDA's sqrt is IEEE; float32 is not compared bit for
    bit) torch's ``sqrt`` as it is."""
    s = torch.sqrt(x)
    if s.dtype != torch.float64 or s.device.type != "cpu":
        return s
    t = _SPLIT * s
    hi = t - (t - s)
    lo = s - hi
    p = s * s
    err = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo
    return s + ((x - p) - err) / (2.0 * s)


class Powers:
    """``x ** k`` of one tensor for several ints k, each exactly as :func:`ipow` computes it,
    the squares ``x^(2^j)`` and every power computed once."""

    def __init__(self, x):
        self.x = x
        self._squares = [x]
        self._done: dict[int, torch.Tensor] = {}

    def __call__(self, k: int):
        if k not in self._done:
            if k < 0:
                self._done[k] = torch.div(1.0, self(-k))
            else:
                e, j, res = k, 0, None
                while e:
                    if e & 1:
                        while len(self._squares) <= j:
                            self._squares.append(self._squares[-1] * self._squares[-1])
                        res = self._squares[j] if res is None else res * self._squares[j]
                    e >>= 1
                    j += 1
                self._done[k] = res
        return self._done[k]


def roots(*squares):
    """:func:`sqrt` of several (n,) tensors in one call (a tuple of (n,) tensors)."""
    return tuple(sqrt(torch.stack(squares)).unbind(0))


def vec(a, b, c):
    """The (3, n) vector of three scalars (tensors (n,) or floats; at least one a tensor)."""
    ref = next(t for t in (a, b, c) if torch.is_tensor(t))
    return torch.stack([t if torch.is_tensor(t) else torch.full_like(ref, t) for t in (a, b, c)])


def dot(a, b):
    """a . b of (3, n) vectors: ``(a0 b0 + a1 b1) + a2 b2`` (a sum over the first axis, which
    torch's CPU reduction accumulates in order: the tests hold it to the kernel's bits)."""
    return (a * b).sum(0)


def norm(a):
    """|a| of a (3, n) vector."""
    return sqrt(dot(a, a))


def cross(a, b):
    """a x b of (3, n) vectors: ``(a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0)``."""
    return a.roll(-1, 0) * b.roll(1, 0) - a.roll(1, 0) * b.roll(-1, 0)


def rows(m, a):
    """M a for the matrix whose rows are m[0], m[1], m[2] ((3, 3, n) or (3, 3, 1)):
    ``(m_j . a)`` for each j."""
    return (m * a.unsqueeze(0)).sum(1)


def cols(m, a):
    """M a for the matrix whose columns are m[0], m[1], m[2]: ``(m0 a0 + m1 a1) + m2 a2``."""
    return (m * a.unsqueeze(1)).sum(0)


_CONSTANTS: dict = {}


def _constant(values, like, dtype=None):
    """A constant tensor of ``values`` on the device of ``like`` (in its dtype, or ``dtype``),
    made once per device and dtype."""
    dtype = dtype or like.dtype
    key = (values, like.device, dtype)
    if key not in _CONSTANTS:
        _CONSTANTS[key] = torch.tensor(values, device=like.device, dtype=dtype)
    return _CONSTANTS[key]


# R(q)'s entries, column by column: base + coef (q_a q_b + sign q_c q_d) (flat indices 4 i + j
# of the products q_i q_j), the kernel's `1 - 2 (q2 q2 + q3 q3)`, `2 (q1 q2 + q0 q3)`, ...
_DCM_A = (10, 6, 7, 6, 5, 11, 7, 11, 5)
_DCM_B = (15, 3, 2, 3, 15, 1, 2, 1, 10)
_DCM_SIGN = (1.0, 1.0, -1.0, -1.0, 1.0, 1.0, 1.0, -1.0, 1.0)
_DCM_BASE = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
_DCM_COEF = (-2.0, 2.0, 2.0, 2.0, -2.0, 2.0, 2.0, 2.0, -2.0)


def quat_dcm(q):
    """The columns of R(q) (b -> a) of q = q_ab ((4, n), scalar first), as a (3, 3, n) tensor
    (``[j]`` column j): the kernel's entries (``1 - 2 (q2 q2 + q3 q3)``, ...), each a sum of
    two products, gathered from the (16, n) products q_i q_j (a minus sign and the factors
    2 and -2 are exact)."""
    n = q.shape[1]
    qq = (q.unsqueeze(1) * q.unsqueeze(0)).reshape(16, n)
    a = qq.index_select(0, _constant(_DCM_A, q, torch.int64))
    b = qq.index_select(0, _constant(_DCM_B, q, torch.int64))
    s = a + _constant(_DCM_SIGN, q).unsqueeze(1) * b
    out = _constant(_DCM_BASE, q).unsqueeze(1) + _constant(_DCM_COEF, q).unsqueeze(1) * s
    return out.reshape(3, 3, n)


# 1/2 q (x) (0, w): component i is the sum over three signed products q_a w_b, in the kernel's
# order (`-q1 w0 - q2 w1 - q3 w2`, `q0 w0 + q2 w2 - q3 w1`, ...)
_RATE_Q = (1, 2, 3, 0, 2, 3, 0, 3, 1, 0, 1, 2)
_RATE_W = (0, 1, 2, 0, 2, 1, 1, 0, 2, 2, 1, 0)
_RATE_SIGN = (-1.0, -1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0)


def quat_rate(q, w):
    """``1/2 q (x) (0, w)`` (4, n): the rate of q (4, n) for the body rate w (3, n)."""
    n = q.shape[1]
    p = q.index_select(0, _constant(_RATE_Q, q, torch.int64)) \
        * w.index_select(0, _constant(_RATE_W, q, torch.int64))
    return 0.5 * (_constant(_RATE_SIGN, q).unsqueeze(1) * p).reshape(4, 3, n).sum(1)


class Atmosphere:
    """Vallado's table on a device in a dtype (:mod:`formation_env.dynamics.atmosphere`)."""

    def __init__(self, device, dtype):
        self.h0 = torch.as_tensor(H0, device=device, dtype=dtype)
        self.rho0 = torch.as_tensor(RHO0, device=device, dtype=dtype)
        self.scale = torch.as_tensor(SCALE, device=device, dtype=dtype)

    def density(self, h):
        """``(rho, H)``: the density [kg/m^3] and scale height [m] at altitudes h (n,) [m]
        (band ``searchsorted(H0, h, right) - 1``, at least 0, as the kernel's ``_density``)."""
        k = (torch.searchsorted(self.h0, h.contiguous(), right=True) - 1).clamp_(min=0)
        s = self.scale[k]
        return self.rho0[k] * torch.exp(-(h - self.h0[k]) / s), s
