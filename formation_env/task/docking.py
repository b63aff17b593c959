"""The docking task of FormationDock6DOF: port geometry, constraints, contact, reward and
observation, defined once for every adapter (and for the shield and the baselines).

Everything here works on batches of n rows with elementwise numpy (every 3x3 product written
out), so a row's result does not depend on the batch it is computed in: the single env, the
vector env and the SB3 VecEnv give the same bits.

Frames and symbols (the target is the leader, the chaser the follower of the physics core;
docs/docking.md has the figure):

* ``R_lb`` target body -> LVLH (the identity when the target is held on LVLH); ``w_bl`` the
  target body's angular velocity relative to LVLH, target body axes; ``R_r = R(q_r)`` chaser
  body -> target body;
* ``delta = R_lb^T p + R_r r_c - r_t``: the chaser's port point minus the target's, target body
  axes (r_t, r_c the ports in their bodies); ``dvel = R_lb^T v - w_bl x (R_lb^T p)
  + R_r (w_r x r_c)`` its rate seen from the target body;
* ``s = delta . a_t`` the axial distance in front of the port face, ``lateral = |delta - s a_t|``,
  ``range = |delta|``; the closing speed ``-d range / dt = -(delta . dvel) / range`` (the same
  in every frame).

Sub-step checks: the adapters check each RK4 substep's chord (the straight segment between the
port offsets at its ends, target body axes) with :func:`segment_events`: a zone crossed and left
within one control step is caught. The true path leaves the chord by at most
``|a| h^2 / 8`` (h the substep, |a| the relative acceleration seen from the target body: below
3 mm with the defaults, 0.05 m/s^2 thrust and 0.5 s substeps).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L

# --- termination reasons (bit flags) -------------------------------------------------------
COLLISION, KEEP_OUT, CORRIDOR, SPEED, ESCAPE, TUMBLING, NONFINITE = 1, 2, 4, 8, 16, 32, 64
REASONS = {COLLISION: "collision", KEEP_OUT: "keep_out", CORRIDOR: "corridor", SPEED: "speed",
           ESCAPE: "escape", TUMBLING: "tumbling", NONFINITE: "nonfinite"}
#: The reasons that are constraint violations (what the shield prevents).
VIOLATIONS = KEEP_OUT | CORRIDOR | SPEED


def reason_names(code: int) -> str:
    """``"corridor"``, ``"collision+speed"``, ...; ``""`` for 0."""
    return "+".join(name for bit, name in REASONS.items() if code & bit)


TERM_NAMES = ("velocity", "rate", "attitude", "range_kernel", "attitude_kernel", "ctrl", "time",
              "terminal")

_DEG = math.pi / 180.0


# --- elementwise vector algebra (row-independent bits) -----------------------------------------
def dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm(a):
    return np.sqrt(dot(a, a))


def cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], -1)


def mv(R, v):
    """R v for R (..., 3, 3), v (..., 3)."""
    return R[..., 0] * v[..., 0, None] + R[..., 1] * v[..., 1, None] + R[..., 2] * v[..., 2, None]


def mtv(R, v):
    """R^T v."""
    return R[..., 0, :] * v[..., 0, None] + R[..., 1, :] * v[..., 1, None] \
        + R[..., 2, :] * v[..., 2, None]


def mtm(A, B):
    """A^T B for (..., 3, 3) stacks."""
    return (A[..., 0, :, None] * B[..., 0, None, :] + A[..., 1, :, None] * B[..., 1, None, :]
            + A[..., 2, :, None] * B[..., 2, None, :])


def dcm(q):
    """R(q) (..., 3, 3) of unit quaternions q (..., 4), scalar first: b -> a for q = q_ab."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def quat_error(q_d, q):
    """conj(q_d) (x) q (..., 4) with its scalar part made non-negative; q_d (4,)."""
    w0, x0, y0, z0 = q_d[0], -q_d[1], -q_d[2], -q_d[3]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    e = np.stack([w0 * w - x0 * x - y0 * y - z0 * z, w0 * x + x0 * w + y0 * z - z0 * y,
                  w0 * y - x0 * z + y0 * w + z0 * x, w0 * z + x0 * y - y0 * x + z0 * w], -1)
    return np.where(e[..., :1] < 0.0, -e, e)


def rotvec(e):
    """The rotation vector (..., 3) [rad] and angle (...,) of canonical unit quaternions e."""
    vn = norm(e[..., 1:])
    theta = 2.0 * np.arctan2(vn, np.clip(e[..., 0], 0.0, 1.0))
    k = np.where(vn > 1e-12, theta / np.maximum(vn, 1e-300), 2.0)
    return e[..., 1:] * k[..., None], theta


# --- the constants of a configuration -----------------------------------------------------------
class Geometry(NamedTuple):
    """The docking geometry and limits of a :class:`~formation_env.dock.config.DockConfig`, as
    arrays and floats (SI, rad)."""

    lvlh: bool
    r_t: np.ndarray
    a_t: np.ndarray
    r_c: np.ndarray
    a_c: np.ndarray
    q_dock: np.ndarray
    tan_c: float
    corridor_range: float
    keep_out: float
    v0: float
    kv: float
    contact_radius: float
    gate_lateral: float
    gate_lo: float
    gate_hi: float
    gate_attitude: float
    gate_rate: float
    escape: float
    max_rate: float


def geometry(config) -> Geometry:
    """The :class:`Geometry` of a DockConfig."""
    d = config.docking
    return Geometry(
        d.target_attitude == "lvlh", np.array(d.target_port_position, float),
        np.array(d.target_port_axis, float), np.array(d.chaser_port_position, float),
        np.array(d.chaser_port_axis, float), np.array(d.docked_quaternion, float),
        math.tan(d.corridor_half_angle_deg * _DEG), d.corridor_range, d.keep_out_radius,
        d.speed_limit_base, d.speed_limit_slope, d.contact_radius, d.gate_lateral,
        d.gate_speed[0], d.gate_speed[1], d.gate_attitude_deg * _DEG, d.gate_rate_deg * _DEG,
        d.escape_range, d.max_rate)


# --- port state -----------------------------------------------------------------------------------
class PortState(NamedTuple):
    """The port-relative state of n rows (see the module docstring): delta, dvel (n, 3) target
    body axes; R_lb, R_r (n, 3, 3); w_bl (n, 3); s, lateral, range, closing (n,), approach
    (n,) the axial closing speed -dvel . a_t; lat (n, 3)
    the lateral offset vector; q_e (n, 4) the attitude error from q_dock, phi (n, 3) its
    rotation vector and theta (n,) its angle; w_r (n, 3) chaser body axes, rate (n,)."""

    delta: np.ndarray
    dvel: np.ndarray
    R_lb: np.ndarray
    R_r: np.ndarray
    w_bl: np.ndarray
    s: np.ndarray
    lat: np.ndarray
    lateral: np.ndarray
    range: np.ndarray
    closing: np.ndarray
    approach: np.ndarray
    q_e: np.ndarray
    phi: np.ndarray
    theta: np.ndarray
    w_r: np.ndarray
    rate: np.ndarray


def lvlh_rate(x, model, r, e_r, h, e_h):
    """The LVLH frame's angular velocity (n, 3) [rad/s], LVLH axes: (r/h (a_p . e_h), 0,
    h/r^2), a_p the leader's perturbing acceleration (from the physics core's derivative);
    r, e_r, h, e_h the leader's ECI position, its direction, its angular momentum r x v and
    that one's direction."""
    dx = np.empty_like(x)
    kernel.derivative_batch(x, np.zeros((x.shape[0], 6)), model, dx)
    rn, hn = norm(r), norm(h)
    a_p = dx[:, L.V_L] + (model[:, L.MU] / rn**3)[:, None] * r
    z = np.zeros_like(rn)
    return np.stack([rn / hn * dot(a_p, e_h), z, hn / (rn * rn)], -1)


def lvlh_rate_of(x, model):
    """:func:`lvlh_rate` of states x (n, 26)."""
    r, v = x[:, L.R_L], x[:, L.V_L]
    h = cross(r, v)
    return lvlh_rate(x, model, r, r / norm(r)[:, None], h, h / norm(h)[:, None])


def target_frame(x, model, lvlh: bool):
    """(R_lb (n, 3, 3), w_bl (n, 3)): the target body's attitude and angular velocity relative
    to LVLH, of states x (n, 26) with model rows ``model`` (n, PARAM_SIZE)."""
    n = x.shape[0]
    if lvlh:
        return np.broadcast_to(np.eye(3), (n, 3, 3)), np.zeros((n, 3))
    r, v = x[:, L.R_L], x[:, L.V_L]
    e_r = r / norm(r)[:, None]
    h = cross(r, v)
    e_h = h / norm(h)[:, None]
    R_il = np.stack([e_r, cross(e_h, e_r), e_h], -1)  # LVLH -> ECI, columns
    R_lb = mtm(R_il, dcm(x[:, L.Q_L]))
    w_lvlh = lvlh_rate(x, model, r, e_r, h, e_h)
    rigid = model[:, L.LEADER_ATTITUDE] == L.ATT_RIGID
    w_l = np.where(rigid[:, None], x[:, L.W_L], 0.0)  # inertial rate, body axes
    return R_lb, w_l - mtv(R_lb, w_lvlh)


def port_state(x, model, g: Geometry) -> PortState:
    """The :class:`PortState` of states x (n, 26) (model rows (n, PARAM_SIZE))."""
    R_lb, w_bl = target_frame(x, model, g.lvlh)
    R_r = dcm(x[:, L.Q_R])
    w_r = x[:, L.W_R]
    p_b = mtv(R_lb, x[:, L.P])
    delta = p_b + mv(R_r, g.r_c) - g.r_t
    dvel = mtv(R_lb, x[:, L.V]) - cross(w_bl, p_b) + mv(R_r, cross(w_r, g.r_c))
    s = dot(delta, g.a_t)
    lat = delta - s[:, None] * g.a_t
    rng = norm(delta)
    closing = -dot(delta, dvel) / np.maximum(rng, 1e-12)
    q_e = quat_error(g.q_dock, x[:, L.Q_R])
    phi, theta = rotvec(q_e)
    approach = -dot(dvel, g.a_t)
    return PortState(delta, dvel, R_lb, R_r, w_bl, s, lat, norm(lat), rng, closing, approach,
                     q_e, phi, theta, w_r, norm(w_r))


def inside_corridor(delta, g: Geometry, slack: float = 0.0):
    """Whether port offsets delta (..., 3) lie in the corridor frustum ``s >= 0, lateral <=
    gate_lateral + s tan(half-angle)`` (a convex set), grown by ``slack`` [m]."""
    s = dot(delta, g.a_t)
    lateral = norm(delta - s[..., None] * g.a_t)
    return (s >= -slack) & (lateral <= g.gate_lateral + slack + s * g.tan_c)


def speed_limit(rng, g: Geometry):
    """The closing-speed limit v0 + k range [m/s]."""
    return g.v0 + g.kv * rng


# --- sub-step events ------------------------------------------------------------------------------
def _sphere_span(a, d, center, radius, end):
    """The part [l1, l2] of the chord a + l d, l in [0, end] (n,), inside the sphere
    (center (3,), radius): (hit (n,) bool, l1, l2)."""
    f = a - center
    A, B, C = dot(d, d), 2.0 * dot(f, d), dot(f, f) - radius * radius
    disc = B * B - 4.0 * A * C
    moving = A > 0.0
    sq = np.sqrt(np.maximum(disc, 0.0))
    A2 = np.where(moving, 2.0 * A, 1.0)
    l1 = np.where(moving, (-B - sq) / A2, 0.0)
    l2 = np.where(moving, (-B + sq) / A2, 0.0)
    hit = np.where(moving, (disc >= 0.0) & (l2 >= 0.0) & (l1 <= end), C <= 0.0)
    return hit, np.clip(l1, 0.0, end), np.clip(l2, 0.0, end)


def _leaves_corridor(a, d, center, radius, end, g):
    """Whether the chord's part inside the sphere leaves the corridor (the corridor is
    convex: the part is inside it iff both its ends are)."""
    hit, l1, l2 = _sphere_span(a, d, center, radius, end)
    p1, p2 = a + l1[:, None] * d, a + l2[:, None] * d
    return hit & ~(inside_corridor(p1, g, 1e-9) & inside_corridor(p2, g, 1e-9))


class Events(NamedTuple):
    """What a substep's chord met, n rows: code (n,) the reason bits; contact, docked (n,)
    bool; lateral and closing (n,) at the contact [m, m/s] (closing: the axial speed); frac
    (n,) the chord fraction of the first event (1.0 when none; the batch turns it into the
    time into the step [s])."""

    code: np.ndarray
    contact: np.ndarray
    docked: np.ndarray
    lateral: np.ndarray
    closing: np.ndarray
    frac: np.ndarray


def segment_events(a: PortState, b: PortState, g: Geometry) -> Events:
    """The events of the substep from port state ``a`` to ``b``: contact (docked or a
    collision), the keep-out sphere or the corridor's reach entered outside the corridor
    (anywhere on the chord), the closing-speed limit (at b, against the limit at the chord's
    closest approach), escape and tumbling (at b)."""
    d = b.delta - a.delta
    n = d.shape[0]
    crossing = (a.s > 0.0) & (b.s <= 0.0)
    lc = np.where(crossing, a.s / np.where(crossing, a.s - b.s, 1.0), 1.0)
    at = a.lat + lc[:, None] * (b.lat - a.lat)
    lat_c = norm(at)
    contact = crossing & (lat_c <= g.contact_radius)
    end = np.where(contact, lc, 1.0)
    code = np.zeros(n, dtype=np.int64)
    code |= np.where(_leaves_corridor(a.delta, d, np.zeros(3), g.corridor_range, end, g),
                     CORRIDOR, 0)
    if g.keep_out > 0.0:
        code |= np.where(_leaves_corridor(a.delta, d, -g.r_t, g.keep_out, end, g), KEEP_OUT, 0)
    # the closest approach of the chord to the port: the lowest limit on it
    dd = np.maximum(dot(d, d), 1e-300)
    lm = np.clip(-dot(a.delta, d) / dd, 0.0, 1.0)
    r_min = norm(a.delta + lm[:, None] * d)
    code |= np.where(b.closing > speed_limit(r_min, g), SPEED, 0)
    code |= np.where(b.range > g.escape, ESCAPE, 0)
    code |= np.where(b.rate > g.max_rate, TUMBLING, 0)
    closing_c = a.approach + lc * (b.approach - a.approach)
    in_gate = ((lat_c <= g.gate_lateral) & (closing_c >= g.gate_lo) & (closing_c <= g.gate_hi)
               & (b.theta <= g.gate_attitude) & (b.rate <= g.gate_rate))
    docked = contact & in_gate & (code & VIOLATIONS == 0)
    code |= np.where(contact & ~docked, COLLISION, 0)
    frac = np.where(contact, lc, 1.0)
    return Events(code, contact, docked, lat_c, closing_c, frac)
