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

    Why one long function (about 115 lines): its three inner helpers (``record``, ``run_to``,
    ``result``) write the same output lists and counters of one integration, and the restart
    loop reads them; as separate functions they would pass that state around by argument,
    hiding the one algorithm (step, detect the crossing, bridge it, restart) across them.
    """
    solver_class = getattr(scipy.integrate, method) if method in _SOLVERS else method
    t0, t1 = float(t_span[0]), float(t_span[1])
    sign = 1.0 if t1 >= t0 else -1.0
    y0 = np.asarray(y0, dtype=float)
    if t_eval is not None:
        t_eval = np.asarray(t_eval, dtype=float)
        if t_eval.ndim != 1 or np.any(sign * np.diff(t_eval) < 0):
            raise ValueError("t_eval must be 1-D and sorted in the direction of integration")
        if np.any(sign * (t_eval - t0) < 0) or np.any(sign * (t_eval - t1) > 0):
            raise ValueError("t_eval must lie within t_span")
    ts, ys = ([t0], [y0]) if t_eval is None else ([], [])
    n_out = 0  # t_eval points written so far
    stats = {"nfev": 0, "n_segments": 0}

    def record(solver):
        """Store the output of the solver's last (accepted, single-band) step."""
        nonlocal n_out
        if t_eval is None:
            ts.append(solver.t)
            ys.append(solver.y.copy())
            return
        k = int(np.searchsorted(sign * t_eval, sign * solver.t, side="right"))
        if k > n_out:
            ts.extend(t_eval[n_out:k])
            ys.extend(np.atleast_2d(solver.dense_output()(t_eval[n_out:k]).T))
            n_out = k

    def bands(y):
        return band_index(altitude_of(y))

    def result(status, message):
        y = np.array(ys).T if ys else np.empty((len(y0), 0))
        return OptimizeResult(
            t=np.array(ts),
            y=y,
            nfev=stats["nfev"],
            njev=0,
            nlu=0,
            status=status,
            message=message,
            success=status >= 0,
            sol=None,
            t_events=None,
            y_events=None,
            n_segments=stats["n_segments"],
        )

    def run_to(t, y, t_bound):
        """Integrate from (t, y) to exactly t_bound, recording every step; new (t, y)."""
        sub = solver_class(fun, t, y, t_bound, rtol=rtol, atol=atol, first_step=abs(t_bound - t))
        while sub.status == "running":
            message = sub.step()
            if sub.status == "failed":
                stats["nfev"] += sub.nfev
                raise _Failed(message)
            record(sub)
        stats["nfev"] += sub.nfev
        return sub.t, sub.y.copy()

    done = "The solver successfully reached the end of the integration interval."
    t, y, first_step = t0, y0, None
    try:
        while True:
            band = bands(y)
            solver = solver_class(fun, t, y, t1, rtol=rtol, atol=atol, first_step=first_step)
            stats["n_segments"] += 1
            crossed = None
            while solver.status == "running":
                t_old, y_old = solver.t, solver.y.copy()
                message = solver.step()
                if solver.status == "failed":
                    stats["nfev"] += solver.nfev
                    raise _Failed(message)
                new = bands(solver.y)
                if np.any(new != band):
                    crossed = (t_old, y_old, solver.t, solver.dense_output(), new)
                    break
                record(solver)
            stats["nfev"] += solver.nfev
            if crossed is None:
                return result(0, done)
            # the step that ended in another band is dropped; the first crossing on its
            # interpolant is t_x
            t_old, y_old, t_new, interp, new = crossed
            t_x = t_new
            for k in np.flatnonzero(new != band):
                edge = BAND_EDGES[band[k]] if new[k] > band[k] else BAND_EDGES[band[k] - 1]
                t_k = _crossing_time(interp, altitude_of, k, edge, t_old, t_new)
                t_x = min(t_x, t_k, key=lambda s: sign * s)
            # integrate again up to just before the crossing (every stage in the old bands),
            # then bridge the crossing with one step of 2 EDGE_MARGIN
            t, y = t_old, y_old
            t_before, t_after = t_x - sign * EDGE_MARGIN, t_x + sign * EDGE_MARGIN
            if sign * (t_before - t) > 0:
                t, y = run_to(t, y, t_before)
            t, y = run_to(t, y, t_after if sign * (t_after - t1) < 0 else t1)
            if t == t1:
                return result(0, done)
            first_step = min(abs(t_new - t_old), abs(t1 - t))
            if stats["n_segments"] > 100_000:
                return result(-1, "too many density-band crossings")
    except _Failed as exc:
        return result(-1, str(exc))


class _Failed(Exception):
    """An adaptive step failed (the solver's message is the argument)."""


def _crossing_time(interp, altitude_of, body, edge, t_a, t_b):
    """The time in [t_a, t_b] where ``body``'s altitude on the interpolant ``interp`` crosses
    ``edge`` [m] (to 1e-12 s); the nearer end if rounding leaves no sign change."""

    def g(s):
        return altitude_of(interp(s))[body] - edge

    g_a, g_b = g(t_a), g(t_b)
    if g_a == 0.0 or g_a * g_b > 0.0:
        return t_a if abs(g_a) <= abs(g_b) else t_b
    return brentq(g, t_a, t_b, xtol=1e-12)
