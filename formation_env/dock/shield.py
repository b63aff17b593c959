"""Run-time assurance for the docking task: the one shield, inside the batch core
(``docking.shield``) and as the Gymnasium wrapper :class:`DockShield` (the same bits).

:func:`filter_commands` replaces an unsafe force command by the nearest safe one (least
squares in the force F [N], chaser body axes; the torque columns pass unchanged) for the three
constraints the chord checks of :func:`formation_env.task.docking.segment_events` enforce: the
keep-out sphere, the corridor and the closing-speed limit. Design (per row, elementwise numpy,
so a row gives the same bits in any batch):

* **One-step prediction.** The drift is integrated with the physics core itself (the RK4
  substeps of one control step with zero force and the commanded torque: every orbital, frame
  and attitude term included, no linearisation); the force enters linearly over the step with
  the zero-order hold, ``dvel += R_f F dt / m``, ``delta += R_f F dt^2 / (2 m)`` (R_f the
  chaser's attitude relative to the target at mid-step, from the prediction: a chaser spun up
  by a random policy turns by up to 9 degrees a step: 0.155 rad/s seen).
* **Closing speed**: one half-space in F, ``-(u . v_next) <= (1 - SPEED_MARGIN) limit(r_lo)
  - e``, u the predicted line of sight, r_lo the step's lowest predicted range less the force's
  reach (the chord's closest approach), e a bound of the linearisation error.
* **Corridor and keep-out**: braking barriers ``n . v_next <= sqrt(2 a_b max(d_next -
  margin, 0))``, d a lower bound of the distance to the forbidden set (the spheres less the
  corridor), n the direction in which it decreases. Inside the corridor d is the larger of the
  distance to a tangent plane of the cone wall and the distance to the spheres; outside it the
  distance to the nearer sphere (convex from outside: no curvature term). Two barriers: on the
  tangent plane at the lateral direction of the end state the command leads to, and on the one
  at the lateral direction of its stopping point ``delta + v |v| / (2 a_b)``, where a chaser
  circling the axis meets the wall; where the command is unsafe a second pass takes the planes
  at the end state of the first pass's safe force. On a plane the braking barrier is exact;
  the cone lies inside each of its tangent planes. (A first version braked on the nearest wall
  point with a curvature term v_az^2 / width in the drift bound: a random policy circling the
  axis at 0.3 m/s drove that term past the whole braking budget and left the corridor.)
  The square root is concave in d
  only above the margin: its secant from max(d - p, margin) to d + p (p the force's reach
  along n) bounds it from below, so each barrier is one conservative half-space in F.
  ``a_b = shield_braking F_max / m - D``, D the predicted drift acceleration without this
  step's torque (the bound must not move with the action) plus the largest port acceleration
  a torque can cause, |r_c| alpha_max; floored at BRAKE_FLOOR of the planned braking. With
  braking below the thrust limit (shield_braking < 1) a state on a barrier can brake onto it
  again in the next step: the set is invariant while the drift stays within its bound.
* **Box** ``|F_i| <= F_max``.

The projection onto the intersection (3 half-spaces and the box, 3 variables) is exact: every
active set of at most 3 constraints (:data:`ACTIVE_SETS`, 106 of them, both box faces of an
axis never together) gives the projection of F onto its affine subspace (the box faces fix
their axes, the half-spaces' 3 x 3 Gram system is solved by its adjugate); the nearest
feasible candidate is the optimum. Only the rows whose command is unsafe are solved, all their
active sets at once along a second array axis. This is chosen over Dykstra's alternating
projections (a fixed iteration count leaves an error and no exact "untouched" test) and over
Clarabel (a solver call per row from Python, not batched, and not bit-stable across rows by
construction). A safe command is returned bit for bit. When no candidate is feasible the
shield brakes: the largest deceleration along the normal of the barrier (or of the speed
half-space, when it alone cannot be met) (``infeasible``).
"""

from __future__ import annotations

import math
from itertools import product
from typing import NamedTuple

import gymnasium as gym
import numpy as np

from formation_env import validation
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.task import docking as T

#: The closing-speed half-space keeps this fraction of the limit in reserve.
SPEED_MARGIN = 0.01
#: a_b never falls below this fraction of shield_braking * F_max / m.
BRAKE_FLOOR = 0.2
#: Feasibility tolerance of a projected candidate [N].
TOL = 1e-9


class Filtered(NamedTuple):
    """The shield's output, n rows: applied (n, 6) the filtered commands (units of the limits);
    intervened (n,) whether the force was changed; correction (n,) |F_safe - F_in| [N];
    infeasible (n,) whether no force met every constraint (the shield braked)."""

    applied: np.ndarray
    intervened: np.ndarray
    correction: np.ndarray
    infeasible: np.ndarray


def _active_sets():
    """(general (C, K), box (C, 3)): the active sets of at most 3 of the K = 3 half-spaces and
    the box faces, the empty one first; box -1 / +1 the lower / upper face of an axis, 0
    free."""
    rows = [(g, b) for g in product((0.0, 1.0), repeat=3) for b in product((0.0, -1.0, 1.0),
                                                                           repeat=3)
            if sum(g) + sum(v != 0.0 for v in b) <= 3]
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


#: The candidate active sets of :func:`project`.
ACTIVE_SETS = _active_sets()


def project(F_in, G, h, fm):
    """The nearest point to F_in (n, 3) of ``{F : G F <= h, |F_i| <= fm_i}`` (G (n, 3, 3) unit
    rows, h (n, 3), fm (3,)): (F (n, 3), feasible (n,) whether the set is non-empty, safe (n,)
    whether F_in itself lies in it; F is F_in where it is safe). Only the unsafe rows are
    solved (each row's arithmetic is the same in any subset)."""
    safe = (T.dot(G, F_in[:, None, :]) <= h).all(-1)
    F = F_in.copy()
    feasible = safe.copy()
    idx = np.flatnonzero(~safe)
    if idx.size:
        F[idx], feasible[idx] = _solve(F_in[idx], G[idx], h[idx], fm)
    return F, feasible, safe


def _solve(F_in, G, h, fm):
    """:func:`project` of rows whose F_in is unsafe: the projection onto each non-empty active
    set's affine subspace (the box faces fix their axes; the half-spaces' 3 x 3 Gram system by
    its adjugate, inactive ones padded with the identity), the nearest feasible one."""
    act, box = ACTIVE_SETS[0][1:], ACTIVE_SETS[1][1:]
    free = box == 0.0
    Fi = F_in[:, None, :]
    F0 = np.where(free, Fi, box * fm)  # (n, C, 3)
    Gc = G[:, None, :, :]
    gt = Gc * (free[:, None, :] * act[:, :, None])  # (n, C, 3, 3), inactive rows zero
    r = (h[:, None, :] - T.dot(Gc, F0[:, :, None, :])) * act
    g0, g1, g2 = gt[:, :, 0], gt[:, :, 1], gt[:, :, 2]
    a, b, c = T.dot(g0, g0) + (1.0 - act[:, 0]), T.dot(g0, g1), T.dot(g0, g2)
    d, e, f = T.dot(g1, g1) + (1.0 - act[:, 1]), T.dot(g1, g2), T.dot(g2, g2) + (1.0 - act[:, 2])
    i00, i01, i02 = d * f - e * e, c * e - b * f, b * e - c * d
    i11, i12, i22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * i00 + b * i01 + c * i02
    ok = det > 1e-12
    det = np.where(ok, det, 1.0)
    r0, r1, r2 = r[..., 0], r[..., 1], r[..., 2]
    l0 = (i00 * r0 + i01 * r1 + i02 * r2) / det
    l1 = (i01 * r0 + i11 * r1 + i12 * r2) / det
    l2 = (i02 * r0 + i12 * r1 + i22 * r2) / det
    F = F0 + l0[..., None] * g0 + l1[..., None] * g1 + l2[..., None] * g2
    slack = T.dot(Gc, F[:, :, None, :]) - h[:, None, :]
    feas = ok & (np.abs(F) <= fm * (1.0 + 1e-12)).all(-1) & (slack <= TOL).all(-1)
    dist = np.where(feas, T.dot(F - Fi, F - Fi), np.inf)
    best = np.argmin(dist, axis=1)
    out = np.take_along_axis(F, best[:, None, None], 1)[:, 0]
    return np.clip(out, -fm, fm), feas.any(1)


class Limits(NamedTuple):
    """The shield's constants of a configuration: fm (3,) the force limits [N], the chaser
    mass [kg], dt [s], the substeps, a_brake [m/s^2] the planned braking, alpha_r [m/s^2] the
    largest port acceleration the torque can cause (|r_c| alpha_max), reach [m] the largest
    port displacement the force causes in a step, the distance margin [m], J_inv (3, 3) the
    chaser's inverse inertia."""

    fm: np.ndarray
    mass: float
    dt: float
    substeps: int
    a_brake: float
    alpha_r: float
    reach: float
    margin: float
    J_inv: np.ndarray


def limits(dp) -> Limits:
    """The :class:`Limits` of DockParams ``dp``."""
    d = dp.config.docking
    fm = np.asarray(dp.scale[:3], dtype=float)
    J = np.asarray(dp.config.scenario.follower.inertia_matrix, dtype=float)
    alpha = float(np.linalg.norm(np.linalg.inv(J), 2)) * float(np.linalg.norm(dp.scale[3:]))
    a_brake = d.shield_braking * float(fm.min()) / dp.mass
    reach = dp.dt ** 2 / (2.0 * dp.mass) * float(np.linalg.norm(fm))
    return Limits(fm, dp.mass, dp.dt, dp.substeps, a_brake,
                  float(np.linalg.norm(dp.geometry.r_c)) * alpha, reach, d.shield_margin,
                  np.linalg.inv(J))


def predict_drift(x, applied, dp):
    """(port state (PortState), R_f (n, 3, 3)) after one control step with zero force and the
    commanded torque (the physics core's RK4 substeps); R_f the chaser body -> target body
    rotation at mid-step (the quaternions' normalised mean), which turns a held body-axes force
    into its mean effect over the step to second order in the rotation."""
    n = x.shape[0]
    U = np.zeros((n, 6))
    U[:, 3:] = dp.scale[3:] * applied[:, 3:]
    out = np.empty_like(x)
    kernel.rk4_batch(np.ascontiguousarray(x), U, dp.model, dp.dt, dp.substeps, out)
    model = np.ascontiguousarray(np.repeat(dp.model, n, 0))
    q0, q1 = x[:, L.Q_R], out[:, L.Q_R]
    same = (q0[:, 0] * q1[:, 0] + q0[:, 1] * q1[:, 1] + q0[:, 2] * q1[:, 2]
            + q0[:, 3] * q1[:, 3]) >= 0.0
    q = q0 + np.where(same[:, None], q1, -q1)
    qn = np.sqrt(q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3])
    return T.port_state(out, model, dp.geometry), T.dcm(q / qn[:, None])


def _sum3(a):
    """a[..., 0] + a[..., 1] + a[..., 2], written out (the same bits in any batch)."""
    return a[..., 0] + a[..., 1] + a[..., 2]


def _unit(v, fallback):
    n = T.norm(v)
    return np.where((n > 1e-12)[:, None], v / np.maximum(n, 1e-300)[:, None], fallback)


def _sphere(delta, center, radius):
    """Distance outside a sphere (n,) and the direction (n, 3) in which it decreases."""
    rel = delta - center
    r = T.norm(rel)
    return r - radius, -rel / np.maximum(r, 1e-12)[:, None]


def spheres(delta, g: T.Geometry):
    """(d (n,), n (n, 3)): the distance outside the nearer of the corridor's sphere and the
    keep-out sphere (convex from outside: a braking barrier on it needs no curvature term) and
    the direction in which it decreases."""
    d, n = _sphere(delta, np.zeros(3), g.corridor_range)
    if g.keep_out > 0.0:
        d_k, n_k = _sphere(delta, -g.r_t, g.keep_out)
        nearer = d_k < d
        d, n = np.where(nearer, d_k, d), np.where(nearer[:, None], n_k, n)
    return d, n


def lateral_direction(lat, fallback, g: T.Geometry):
    """Unit vectors (n, 3) of lateral offsets lat (n, 3), or of ``fallback`` (then a fixed
    perpendicular of the port axis) where they vanish."""
    e1 = np.cross(g.a_t, [1.0, 0.0, 0.0] if abs(g.a_t[0]) < 0.9 else [0.0, 1.0, 0.0])
    e = _unit(fallback, e1 / np.linalg.norm(e1))
    return _unit(lat, e)


def barrier_geometry(delta, e, g: T.Geometry):
    """(d (n,), n (n, 3)): a lower bound of the distance from port offsets delta (n, 3) to the
    forbidden set (the spheres less the corridor) and the direction in which it decreases.
    Inside the corridor: the larger of the distance to the cone wall's tangent plane along the
    generator at the lateral direction e (n, 3) (a plane: the braking barrier on it is exact;
    the cone lies inside every such plane) and the distance to the spheres; outside it: the
    distance to the spheres."""
    s = T.dot(delta, np.broadcast_to(g.a_t, delta.shape))
    lat = delta - s[:, None] * g.a_t
    k = math.sqrt(1.0 + g.tan_c ** 2)
    width = g.gate_lateral + g.tan_c * s
    plane = (width - T.dot(e, lat)) / k
    n_plane = (e - g.tan_c * g.a_t) / k
    d_b, n_b = spheres(delta, g)
    inside = (s >= 0.0) & (T.norm(lat) <= width)
    use = inside & (plane >= d_b)
    return np.where(use, plane, d_b), np.where(use[:, None], n_plane, n_b)


def speed_halfspace(ps0, pe, R_f, lim: Limits, g: T.Geometry):
    """(g (n, 3), h (n,)) of the closing-speed condition at the step's end (R_f the force's
    mean turn into target body axes)."""
    u = pe.delta / np.maximum(pe.range, 1e-12)[:, None]
    r_lo = np.maximum(np.minimum(ps0.range, pe.range) - lim.reach, 0.0)
    v_perp = T.norm(pe.dvel - T.dot(pe.dvel, u)[:, None] * u)
    err = v_perp * np.minimum(lim.reach / np.maximum(pe.range - lim.reach, 1e-9), 1.0)
    L_e = (1.0 - SPEED_MARGIN) * T.speed_limit(r_lo, g) - err
    return -T.mtv(R_f, u) * (lim.dt / lim.mass), L_e + T.dot(u, pe.dvel)


def braking(ps0, pe, torque_dv, lim: Limits):
    """a_b (n,) [m/s^2]: the planned braking less the drift bound (the predicted drift
    acceleration without this step's torque, which the bound must not depend on, and the
    largest acceleration a torque gives the port), floored at BRAKE_FLOOR of the plan."""
    D = T.norm(pe.dvel - ps0.dvel - torque_dv) / lim.dt + lim.alpha_r
    return np.maximum(lim.a_brake - D, BRAKE_FLOOR * lim.a_brake)


def barrier_halfspace(d, n, a_b, R_f, pe, lim: Limits):
    """(g (n, 3), h (n,)) of the braking barrier ``n . v_next <= sqrt(2 a_b max(d_next -
    margin, 0))`` at the step's end (d, n at the drift prediction pe), in its secant form."""
    nb = T.mtv(R_f, n)  # chaser body axes
    c2 = lim.dt ** 2 / (2.0 * lim.mass)
    p = c2 * _sum3(np.abs(nb) * lim.fm)
    # f(d) = sqrt(2 a_b max(d - margin, 0)) is concave only above the margin: the secant from
    # max(d - p, margin) to d + p bounds it from below on all of [d - p, d + p]
    d1 = np.maximum(d - p, lim.margin)
    d2 = d + p
    f1 = np.sqrt(2.0 * a_b * (d1 - lim.margin))
    f2 = np.sqrt(2.0 * a_b * np.maximum(d2 - lim.margin, 0.0))
    span = d2 - d1
    slope = np.where(span > 1e-12, (f2 - f1) / np.where(span > 1e-12, span, 1.0), 0.0)
    # n . v_next + q dt / m <= f1 + slope (d - c2 q - d1), q = n . R_r F
    return (nb * (lim.dt / lim.mass + slope * c2)[:, None],
            f1 + slope * (d - d1) - T.dot(n, pe.dvel))


def barriers(pe, R_f, a_b, F_ref, lim: Limits, g: T.Geometry):
    """The two braking barriers, on the cone's tangent planes at the lateral direction of the
    end state under the force F_ref (n, 3) and at that of its stopping point ``delta + v |v| /
    (2 a_b)`` (where a chaser circling the axis meets the wall)."""
    c2 = lim.dt ** 2 / (2.0 * lim.mass)
    delta = pe.delta + T.mv(R_f, F_ref) * c2
    v = pe.dvel + T.mv(R_f, F_ref) * (lim.dt / lim.mass)
    s = T.dot(delta, np.broadcast_to(g.a_t, delta.shape))
    lat = delta - s[:, None] * g.a_t
    v_lat = v - T.dot(v, np.broadcast_to(g.a_t, v.shape))[:, None] * g.a_t
    e = lateral_direction(lat, v_lat, g)
    stop = lat + v_lat * (T.norm(v) / (2.0 * a_b))[:, None]
    out = []
    for direction in (e, lateral_direction(stop, e, g)):
        d, n = barrier_geometry(pe.delta, direction, g)
        out.append(barrier_halfspace(d, n, a_b, R_f, pe, lim))
    return out


def _normalised(gs, hs):
    """Unit rows: G (n, k, 3), h (n, k) of the half-spaces (g, h) given."""
    G = np.stack(gs, 1)
    h = np.stack(hs, 1)
    scale = np.maximum(T.norm(G), 1e-300)
    return G / scale[..., None], h / scale


def constraints(ps, pe, R_f, a_b, F_ref, lim: Limits, g: T.Geometry):
    """(G (n, 3, 3), h (n, 3)): the speed half-space and the two barriers (planes chosen at
    the end state under F_ref) as unit rows; rows with a non-finite prediction get none."""
    G, h = _normalised(*zip(speed_halfspace(ps, pe, R_f, lim, g),
                            *barriers(pe, R_f, a_b, F_ref, lim, g), strict=True))
    finite = np.isfinite(G).all((1, 2)) & np.isfinite(h).all(1)
    return np.where(finite[:, None, None], G, 0.0), np.where(finite[:, None], h, 1.0)


def _rows(t, idx):
    return type(t)(*(a[idx] for a in t))


def limit_rate(x, ps, applied, dp) -> np.ndarray:
    """The applied commands with the torque clamped, within the corridor's reach of the port,
    so that each axis of the predicted relative rate ``w_r + dt tau / J_ii`` stays within
    ``shield_max_rate_deg`` (gyroscopic and target terms neglected: a governor, not a bound).
    Near the face a spinning chaser swings its port across the narrow corridor faster than the
    force's barriers can follow (random torques spun chasers to 3 deg/s there)."""
    d, g = dp.config.docking, dp.geometry
    near = ps.range <= g.corridor_range
    if not near.any() or d.shield_max_rate_deg <= 0.0:
        return applied
    J = np.diag(np.asarray(dp.config.scenario.follower.inertia_matrix, dtype=float))
    tau_max = dp.scale[3:]
    w_lim = math.radians(d.shield_max_rate_deg)
    w = ps.w_r
    lo = np.maximum(J * (-w_lim - w) / dp.dt, -tau_max)
    hi = np.minimum(J * (w_lim - w) / dp.dt, tau_max)
    tau = applied[:, 3:] * tau_max
    clamped = np.minimum(np.maximum(tau, lo), np.maximum(hi, lo))
    out = applied.copy()
    out[:, 3:] = np.where(near[:, None], clamped / tau_max, applied[:, 3:])
    return out


def filter_commands(x, ps, applied, dp) -> Filtered:
    """The shield (see the module docstring) of states x (n, 26) with port states ps, applied
    commands (n, 6) (units of the limits, in [-1, 1]) and DockParams dp. The barriers' planes
    are taken at the end state the command leads to; where it is unsafe, a second pass takes
    them at the first pass's safe force's end state (a safe command is judged on the planes of
    its own path)."""
    g, lim = dp.geometry, limits(dp)
    applied_in = applied
    applied = limit_rate(x, ps, applied, dp)
    turned = (applied[:, 3:] != applied_in[:, 3:]).any(1)
    F_in = applied[:, :3] * lim.fm
    with np.errstate(all="ignore"):
        pe, R_f = predict_drift(x, applied, dp)
        tau = applied[:, 3:] * dp.scale[3:]
        dw = T.mv(np.broadcast_to(lim.J_inv, (x.shape[0], 3, 3)), tau) * dp.dt
        a_b = braking(ps, pe, T.mv(ps.R_r, T.cross(dw, np.broadcast_to(g.r_c, dw.shape))), lim)
        G, h = constraints(ps, pe, R_f, a_b, F_in, lim, g)
        F, feasible, safe = project(F_in, G, h, lim.fm)
        idx = np.flatnonzero(~safe)
        if idx.size:
            G[idx], h[idx] = constraints(_rows(ps, idx), _rows(pe, idx), R_f[idx], a_b[idx],
                                         F[idx], lim, g)
            F[idx], feasible[idx], _ = project(F_in[idx], G[idx], h[idx], lim.fm)
        alone = -_sum3(np.abs(G) * lim.fm) <= h  # each half-space meets the box
        barrier = np.where((~alone[:, 1] | alone[:, 2])[:, None], G[:, 1], G[:, 2])
        normal = np.where((~alone[:, 0] & alone[:, 1:].all(1))[:, None], G[:, 0], barrier)
        F = np.where(feasible[:, None], F, -lim.fm * np.sign(normal))
    intervened = ~safe | turned
    out = applied.copy()
    out[:, :3] = np.where(~safe[:, None], F / lim.fm, applied[:, :3])
    correction = np.where(intervened, T.norm(F - F_in), 0.0)
    return Filtered(out, intervened, correction, intervened & ~feasible)


def inverse_action(u, k: float):
    """An action a (..., 3) whose action map ``sign(a) |a|^k`` gives the applied u: exactly for
    k = 1 (u itself); otherwise u^(1/k) nudged by up to 4 ulps toward u's preimage, exact where
    the map has one."""
    if k == 1.0:
        return u
    a = np.sign(u) * np.abs(u) ** (1.0 / k)
    for _ in range(4):
        got = np.sign(a) * np.abs(a) ** k
        a = np.where(got < u, np.nextafter(a, np.inf), np.where(got > u, np.nextafter(a, -np.inf),
                                                                a))
    return a


class DockShield(gym.Wrapper):
    """The shield as a wrapper of a single docking env built without it: each action is
    filtered by :func:`filter_commands` on the env's batch (``env.unwrapped.batch``) before
    the env steps, so the trajectory is the same, bit for bit, as the env's with
    ``docking={"shield": True}`` with the default action exponent k = 1. With k != 1 the
    filtered force goes back through the inverse action map, nudged by ulps toward an exact
    preimage; a -> sign(a) |a|^k does not reach every double, so the trajectory then agrees
    to rounding (about 1e-16 relative per step), not bit for bit. ``info`` gets
    ``shield_intervened``, ``shield_correction`` [N] and ``shield_interventions`` (this
    episode's count), as the core's shield writes them.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        batch = getattr(env.unwrapped, "batch", None)
        if batch is None or not hasattr(batch, "dp"):
            raise TypeError(f"DockShield wraps a FormationDock6DOF-v0 env (with .batch), got "
                            f"{type(env.unwrapped).__name__}")
        if batch.dp.config.docking.shield:
            raise ValueError("the env already shields its actions (docking.shield=True): wrap "
                             "an env built without it, or drop the wrapper")
        self._count = 0
        self._reset_seen = False

    def reset(self, **kwargs):
        out = self.env.reset(**kwargs)
        self._count = 0
        self._reset_seen = True
        return out

    def step(self, action):
        if not self._reset_seen:
            return self.env.step(action)  # the env raises its own error
        batch = self.env.unwrapped.batch
        a = validation.check_action(action, 1, single=True)
        f = filter_commands(batch.x, batch.port_state(), batch.applied(a), batch.dp)
        safe = np.array(a[0], dtype=np.float64)
        if f.intervened[0]:
            safe = inverse_action(f.applied[0], batch.dp.k)
        obs, reward, terminated, truncated, info = self.env.step(safe)
        self._count += int(f.intervened[0])
        info = {**info, "shield_intervened": bool(f.intervened[0]),
                "shield_correction": float(f.correction[0]),
                "shield_interventions": self._count}
        return obs, reward, terminated, truncated, info
