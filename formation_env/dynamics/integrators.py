"""Integrators: batched fixed-step RK4 (the environment's engine) and an adaptive reference.

``rk4_step`` is the control step: the input is held over ``dt`` (zero-order hold) and the state
advanced with ``substeps`` classical RK4 steps of the compiled derivative. ``solve_adaptive``
integrates the same derivative with an adaptive scipy solver (DOP853) for reference runs.

Density bands. With drag on, the derivative is only piecewise smooth: the exponential density
table (:mod:`formation_env.dynamics.atmosphere`) changes its scale height, and by a few 1e-6 its
value, at every band edge. An adaptive step that straddles an edge sees a kink its error
estimate is not built for; measured on the seed's orbit, stepping blindly across the edges left
DOP853 (rtol 1e-11) 5e-5 m off the independent truth after 2000 s, worse than the env's RK4
(4e-7 m). ``solve_adaptive`` therefore stops at each edge crossing of either spacecraft and
restarts there, so that every step it keeps lies inside one band of each spacecraft's density:
when a step ends in another band than it began, that step is dropped, the crossing time is
found on its dense output, the interval is integrated again up to just before the crossing,
a step of 2 ``EDGE_MARGIN`` bridges it, and a fresh solver starts just past it. The density
model itself (and so the RK4 path) is untouched. See docs/model.md, "Validation".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import scipy.integrate
from scipy.integrate import solve_ivp
from scipy.optimize import OptimizeResult, brentq

from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.dynamics.atmosphere import BAND_EDGES, band_index

#: Half-width [s] of the bridge over a band-edge crossing at t_x: the integration in the old
#: bands ends at t_x - EDGE_MARGIN, one step of 2 EDGE_MARGIN takes it to t_x + EDGE_MARGIN, and
#: the next segment starts there, inside the new band. Only that bridging step mixes the two
#: bands: its error is ~2e-6 s x the density jump (<= 1.6e-5 relative above 150 km), i.e.
#: ~1e-20 m/s on the seed's orbit. (Ending a step *past* the edge instead would weigh the new
#: band's density at its last stage by a fraction of the whole step.)
EDGE_MARGIN = 1e-6

_SOLVERS = ("RK23", "RK45", "DOP853", "Radau", "BDF", "LSODA")

#: Scale of the attitude states' tolerances (rtol and the default atol of the quaternions and
#: rates) relative to the translational ones in :func:`solve_adaptive`. A quaternion's local
#: errors add up, step after step, into the attitude angle, which no later step corrects: with
#: the translational tolerances on the attitude too (factor 1), DOP853 at rtol 1e-11 was
#: 4.2e-9 rad off the independent truth after 2000 s for a follower spinning at 0.05 rad/s on
#: the seed's orbit (drag on); at 0.01, 3.3e-11 rad, for 1.6x the derivative evaluations (0.1:
#: 4.0e-10 rad, 1.25x). The env's RK4 (1 s, 2 substeps): 6.0e-8 rad (1 substep: 9.6e-7).
ATTITUDE_TOL_FACTOR = 0.01
#: scipy's smallest accepted rtol is 100 eps (2.2e-14); stay just above it.
RTOL_FLOOR = 2.3e-14
_ATTITUDE_BLOCKS = (L.Q_L, L.W_L, L.Q_R, L.W_R)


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


def altitudes(y, r_earth):
    """The leader's and the follower's altitude [m] over the spherical Earth for one state (26,),
    as the kernel computes them for the density: ``|r_l| - R_E`` and ``|(|r_l| + x, y, z)| - R_E``.
    """
    rl = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    x = rl + y[13]
    return rl - r_earth, math.sqrt(x * x + y[14] * y[14] + y[15] * y[15]) - r_earth


def density_bodies(prm):
    """Which spacecraft's density enters the derivative, ``(leader, follower)`` (bools), for one
    parameter vector: the follower's whenever drag is on; the leader's when it is free (its drag
    then moves it and its LVLH frame) or rigid with the drag torque on."""
    if prm[L.USE_DRAG] == 0.0:
        return False, False
    rigid = int(prm[L.LEADER_ATTITUDE]) == L.ATT_RIGID
    leader = prm[L.LEADER_MODE] == L.FREE or (rigid and prm[L.USE_DRAG_TORQUE] != 0.0)
    return bool(leader), True


def adaptive_tolerances(rtol=1e-11, atol=None):
    """The per-component ``(rtol, atol)`` arrays (26,) :func:`solve_adaptive` integrates with.

    A float ``rtol`` applies to the translational states and ``rtol * ATTITUDE_TOL_FACTOR``
    (floored at ``RTOL_FLOOR``) to the attitude states; an array is returned as it is. ``atol``
    None gives the default scales (see :func:`solve_adaptive`); anything else is returned as
    given.
    """
    if np.ndim(rtol) == 0:
        rtol_vec = np.full(L.STATE_SIZE, float(rtol))
        for block in _ATTITUDE_BLOCKS:
            rtol_vec[block] = max(float(rtol) * ATTITUDE_TOL_FACTOR, RTOL_FLOOR)
        rtol = rtol_vec
    if atol is None:
        atol = np.full(L.STATE_SIZE, 1e-12 * ATTITUDE_TOL_FACTOR)
        atol[L.R_L], atol[L.V_L], atol[L.P], atol[L.V] = 1e-6, 1e-9, 1e-9, 1e-12
    return rtol, atol


def solve_adaptive(
    x0, u, prm, t_span, t_eval=None, rtol=1e-11, atol=None, method="DOP853", band_edges=True
):
    """Integrate one state ``x0`` (26,) with constant input ``u`` (6,) over ``t_span`` [s].

    Returns a scipy OdeResult-like result (``.t``, ``.y`` of shape (26, len(t)), ``.nfev``,
    ``.status``, ``.message``, ``.success``, and ``.n_segments``: the number of pieces between
    density-band crossings). ``rtol`` (a float) is the relative tolerance of the translational
    states; the attitude states (quaternions and rates of both bodies) get ``rtol *
    ATTITUDE_TOL_FACTOR``, floored at scipy's 100 eps (an array rtol of shape (26,) is used as
    given). ``atol`` defaults to a per-component scale: 1e-6 m on the leader's ECI position,
    1e-9 m/s on its velocity, 1e-9 m and 1e-12 m/s on the relative state, and
    ``1e-12 * ATTITUDE_TOL_FACTOR`` on quaternions and rates. ``method`` names a scipy solver
    (``"DOP853"``, ``"RK45"``, ...). With drag on and ``band_edges`` true (the default) the
    integration restarts at every density-band crossing of either spacecraft (see the module
    docstring); otherwise it is one plain :func:`scipy.integrate.solve_ivp` run.
    """
    x0, u, prm = as_batch(x0, u, prm)
    rtol, atol = adaptive_tolerances(rtol, atol)
    buf = np.empty_like(x0)

    def f(_t, y):
        kernel.derivative_batch(y[None, :], u, prm, buf)
        return buf[0].copy()

    watch = [k for k, on in enumerate(density_bodies(prm[0])) if on and band_edges]
    if not watch:
        sol = solve_ivp(f, t_span, x0[0], method=method, t_eval=t_eval, rtol=rtol, atol=atol)
        sol.n_segments = 1
        return sol
    r_earth = float(prm[0, L.RE])

    def altitude_of(y):
        return np.array(altitudes(y, r_earth))[watch]

    return solve_across_bands(f, t_span, x0[0], altitude_of, t_eval, rtol, atol, method)


def solve_across_bands(
    fun, t_span, y0, altitude_of, t_eval=None, rtol=1e-11, atol=1e-12, method="DOP853"
):
    """``solve_ivp(fun, t_span, y0, ...)`` for a right-hand side that uses the density table,
    restarted at every band-edge crossing (see the module docstring).

    ``altitude_of(y)`` gives the altitudes [m] (1-D array) of the bodies whose density enters
    ``fun`` (the same altitudes the density is evaluated at). ``method`` is the name of a scipy
    solver or an ``OdeSolver`` class. Returns an OdeResult-like result with ``n_segments``, the
    number of pieces between crossings. A body that crosses an edge and back within one step is
    not seen (as with solve_ivp's events).

    The algorithm: run a solver until a step ends in other bands than it began in
    (:meth:`_BandedRun.segment`), find the first crossing on that step's interpolant
    (:func:`_first_crossing`), integrate again up to it and bridge it
    (:meth:`_BandedRun.bridge`), and restart just past it.
    """
    solver_class = getattr(scipy.integrate, method) if method in _SOLVERS else method
    t0, t1 = float(t_span[0]), float(t_span[1])
    y0 = np.asarray(y0, dtype=float)
    run = _BandedRun(fun, solver_class, rtol, atol, (t0, t1), y0, t_eval)

    def bands(y):
        return band_index(altitude_of(y))

    t, y, first_step = t0, y0, None
    try:
        while True:
            band = bands(y)
            crossed = run.segment(t, y, first_step, band, bands)
            if crossed is None:
                return run.result(0, _DONE)
            t, y = run.bridge(crossed, _first_crossing(crossed, band, altitude_of, run.sign))
            if t == t1:
                return run.result(0, _DONE)
            first_step = min(abs(crossed.t_new - crossed.t_old), abs(t1 - t))
            if run.n_segments > 100_000:
                return run.result(-1, "too many density-band crossings")
    except _Failed as exc:
        return run.result(-1, str(exc))


_DONE = "The solver successfully reached the end of the integration interval."


class _Failed(Exception):
    """An adaptive step failed (the solver's message is the argument)."""


class _Crossing(NamedTuple):
    """The step of a :func:`solve_across_bands` segment that ended in other bands (dropped)."""

    t_old: float  # where it began [s]
    y_old: np.ndarray
    t_new: float  # where it ended [s]
    interp: object  # its dense output
    bands: np.ndarray  # the bands it ended in (one per body)


class _BandedRun:
    """The output and counters of one :func:`solve_across_bands` integration, which its
    segments and bridges write: the kept times and states (every accepted step, or the
    ``t_eval`` points passed so far), the function evaluations and the segment count."""

    def __init__(self, fun, solver_class, rtol, atol, t_span, y0, t_eval):
        self.fun, self.solver_class, self.rtol, self.atol = fun, solver_class, rtol, atol
        self.t0, self.t1 = t_span
        self.sign = 1.0 if self.t1 >= self.t0 else -1.0
        self.n_y = len(y0)
        self.t_eval = None if t_eval is None else self._checked(t_eval)
        self.ts, self.ys = ([self.t0], [y0]) if t_eval is None else ([], [])
        self.n_out = 0  # t_eval points written so far
        self.nfev = 0
        self.n_segments = 0

    def _checked(self, t_eval):
        t_eval = np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1 or np.any(self.sign * np.diff(t_eval) < 0):
            raise ValueError("t_eval must be 1-D and sorted in the direction of integration")
        if np.any(self.sign * (t_eval - self.t0) < 0) or np.any(self.sign * (t_eval - self.t1) > 0):
            raise ValueError("t_eval must lie within t_span")
        return t_eval

    def record(self, solver):
        """Store the output of the solver's last (accepted, single-band) step."""
        if self.t_eval is None:
            self.ts.append(solver.t)
            self.ys.append(solver.y.copy())
            return
        t_eval, sign = self.t_eval, self.sign
        k = int(np.searchsorted(sign * t_eval, sign * solver.t, side="right"))
        if k > self.n_out:
            self.ts.extend(t_eval[self.n_out:k])
            self.ys.extend(np.atleast_2d(solver.dense_output()(t_eval[self.n_out:k]).T))
            self.n_out = k

    def segment(self, t, y, first_step, band, bands):
        """Integrate from (t, y) towards t1 with a fresh solver, recording each step that stays
        in ``band`` (``bands(y)``: the bands of a state); the :class:`_Crossing` of the first
        step that does not, or None when t1 is reached."""
        solver = self.solver_class(self.fun, t, y, self.t1, rtol=self.rtol, atol=self.atol,
                                   first_step=first_step)
        self.n_segments += 1
        crossed = None
        while solver.status == "running":
            t_old, y_old = solver.t, solver.y.copy()
            message = solver.step()
            if solver.status == "failed":
                self.nfev += solver.nfev
                raise _Failed(message)
            new = bands(solver.y)
            if np.any(new != band):
                crossed = _Crossing(t_old, y_old, solver.t, solver.dense_output(), new)
                break
            self.record(solver)
        self.nfev += solver.nfev  # after the dense output, which may evaluate fun
        return crossed

    def bridge(self, crossed, t_x):
        """Integrate again from the start of the dropped step up to just before the crossing
        t_x (every stage in the old bands), then over it with one step of 2 EDGE_MARGIN (or to
        t1 if that comes first); the new (t, y)."""
        sign = self.sign
        t, y = crossed.t_old, crossed.y_old
        t_before, t_after = t_x - sign * EDGE_MARGIN, t_x + sign * EDGE_MARGIN
        if sign * (t_before - t) > 0:
            t, y = self.run_to(t, y, t_before)
        return self.run_to(t, y, t_after if sign * (t_after - self.t1) < 0 else self.t1)

    def run_to(self, t, y, t_bound):
        """Integrate from (t, y) to exactly t_bound, recording every step; new (t, y)."""
        sub = self.solver_class(self.fun, t, y, t_bound, rtol=self.rtol, atol=self.atol,
                                first_step=abs(t_bound - t))
        while sub.status == "running":
            message = sub.step()
            if sub.status == "failed":
                self.nfev += sub.nfev
                raise _Failed(message)
            self.record(sub)
        self.nfev += sub.nfev
        return sub.t, sub.y.copy()

    def result(self, status, message):
        """The OdeResult-like result of what is recorded so far."""
        y = np.array(self.ys).T if self.ys else np.empty((self.n_y, 0))
        return OptimizeResult(t=np.array(self.ts), y=y, nfev=self.nfev, njev=0, nlu=0,
                              status=status, message=message, success=status >= 0, sol=None,
                              t_events=None, y_events=None, n_segments=self.n_segments)


def _first_crossing(crossed, band, altitude_of, sign):
    """The first time (in the direction of integration) on the dropped step's interpolant at
    which a body leaves its band ``band`` for the one it ended in."""
    t_x = crossed.t_new
    for k in np.flatnonzero(crossed.bands != band):
        edge = BAND_EDGES[band[k]] if crossed.bands[k] > band[k] else BAND_EDGES[band[k] - 1]
        t_k = _crossing_time(crossed.interp, altitude_of, k, edge, crossed.t_old, crossed.t_new)
        t_x = min(t_x, t_k, key=lambda s: sign * s)
    return t_x


def _crossing_time(interp, altitude_of, body, edge, t_a, t_b):
    """The time in [t_a, t_b] where ``body``'s altitude on the interpolant ``interp`` crosses
    ``edge`` [m] (to 1e-12 s); the nearer end if rounding leaves no sign change."""

    def g(s):
        return altitude_of(interp(s))[body] - edge

    g_a, g_b = g(t_a), g(t_b)
    if g_a == 0.0 or g_a * g_b > 0.0:
        return t_a if abs(g_a) <= abs(g_b) else t_b
    return brentq(g, t_a, t_b, xtol=1e-12)
