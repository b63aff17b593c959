"""Integrators: batched fixed-step RK4 (the environment's engine) and an adaptive reference.

``rk4_step`` is the control step: the input is held over ``dt`` (zero-order hold) and the state
advanced with ``substeps`` classical RK4 steps of the compiled derivative. ``solve_adaptive``
integrates the same derivative with scipy's ``solve_ivp`` for reference runs.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L


def as_batch(x, u, prm):
    """Validate shapes and return C-contiguous float64 arrays (n, 26), (n, 6), (n, P)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim not in (1, 2) or x.shape[-1] != L.STATE_SIZE:
        raise ValueError(
            f"state must have shape (n, {L.STATE_SIZE}) or ({L.STATE_SIZE},), got {x.shape}"
        )
    x = np.ascontiguousarray(np.atleast_2d(x))
    n = x.shape[0]
    u = np.asarray(u, dtype=np.float64)
    if u.shape not in ((6,), (n, 6)):
        raise ValueError(f"input u must have shape (6,) or ({n}, 6), got {u.shape}")
    prm = np.asarray(prm, dtype=np.float64)
    if prm.shape not in ((L.PARAM_SIZE,), (n, L.PARAM_SIZE)):
        raise ValueError(
            f"params must have shape ({L.PARAM_SIZE},) or ({n}, {L.PARAM_SIZE}), got {prm.shape}"
        )
    u = np.ascontiguousarray(np.broadcast_to(u, (n, 6)))
    prm = np.ascontiguousarray(np.broadcast_to(prm, (n, L.PARAM_SIZE)))
    return x, u, prm


def derivative(x, u, prm):
    """dx/dt from the compiled kernel; shapes as in :func:`as_batch`, result (n, 26)."""
    x, u, prm = as_batch(x, u, prm)
    out = np.empty_like(x)
    kernel.derivative_batch(x, u, prm, out)
    return out


def rk4_step(x, u, prm, dt, substeps=1, out=None):
    """One control step of length ``dt`` [s]: RK4 with ``substeps`` substeps, u held constant.

    Returns the new states (n, 26) (in ``out`` when given, which may be ``x`` itself).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be > 0 s, got {dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps}")
    x, u, prm = as_batch(x, u, prm)
    if out is None:
        out = np.empty_like(x)
    kernel.rk4_batch(x, u, prm, float(dt), int(substeps), out)
    return out


def solve_adaptive(x0, u, prm, t_span, t_eval=None, rtol=1e-11, atol=None, method="DOP853"):
    """Integrate one state ``x0`` (26,) with constant input ``u`` (6,) over ``t_span`` [s].

    Returns scipy's OdeResult (``.t``, ``.y`` of shape (26, len(t))). ``atol`` defaults to a
    per-component scale: 1e-6 m on the leader's ECI position, 1e-9 m/s on its velocity, 1e-12 on
    quaternions and rates, 1e-9 m and 1e-12 m/s on the relative state.
    """
    x0, u, prm = as_batch(x0, u, prm)
    if atol is None:
        atol = np.full(L.STATE_SIZE, 1e-12)
        atol[L.R_L], atol[L.V_L], atol[L.P], atol[L.V] = 1e-6, 1e-9, 1e-9, 1e-12
    buf = np.empty_like(x0)

    def f(_t, y):
        kernel.derivative_batch(y[None, :], u, prm, buf)
        return buf[0].copy()

    return solve_ivp(f, t_span, x0[0], method=method, t_eval=t_eval, rtol=rtol, atol=atol)
