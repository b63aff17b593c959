"""Independent inertial truth for leader-follower formation flying.

This module is the reference the library's dynamics are tested against. It shares nothing with
the library except the physical constants (:mod:`formation_env.constants`) and the atmosphere
table (:func:`formation_env.dynamics.atmosphere.density`); every frame, quaternion and
perturbation formula is written out again here, from first principles, with numpy and scipy only.

Model
-----
Both spacecraft are propagated in the Earth-centred inertial frame (ECI, Earth pole = z axis):

* translation: point-mass gravity, optional J2 and J3, optional drag in a co-rotating atmosphere,
  and for the follower an optional constant control force (given in LVLH or in follower body
  axes);
* attitude: rigid bodies ``J w_dot = -w x J w + tau`` with Hamilton, scalar-first quaternions,
  optional gravity-gradient and drag torques, and for the follower an optional constant control
  torque in its body axes.

Integrated state and why
------------------------
The state integrated by :func:`scipy.integrate.solve_ivp` (DOP853) is ::

    y = [r_l (3), v_l (3), dr (3), dv (3), q_if (4), w_f (3), (q_il (4), w_l (3))]

i.e. the leader's absolute ECI position and velocity and the follower's ECI *offset*
``dr = r_f - r_l``, ``dv = v_f - v_l``. These are still the full, unlinearised inertial equations
(``dr_ddot = a_f(r_l + dr, v_l + dv) - a_l(r_l, v_l)`` exactly), only expressed in a variable whose
size is the formation's size (~1 km) rather than the orbit's (~7000 km). Two things follow:

* the integrator's relative tolerance acts on the offset itself, so the relative position is
  accurate to ``rtol * |dr|`` per step instead of ``rtol * |r|`` (seven orders of magnitude
  better than differencing two absolute propagations);
* the differential point-mass gravity, the large term, is evaluated in a cancellation-free form
  (Encke/Battin, see :func:`differential_central_gravity`), so no 9 m/s^2 quantities are
  subtracted. The J2 and drag differences are formed directly: their magnitudes (<= 1e-2 m/s^2)
  make the rounding of the difference ~1e-18 m/s^2, i.e. < 1e-11 m after 2000 s.

The leader's absolute error (~1e-5 m at rtol = 1e-12) enters the relative state only through the
orientation of the LVLH frame (~1e-12 rad, times |dr|) and through the gravity gradient
(~1e-12 relative), both negligible.

Quaternions are integrated with the exact kinematics ``q_dot = q (x) [0, w] / 2`` (norm-preserving
analytically; the numerical drift of ``|q|`` is a check on the integration, see the tests) and are
normalised only where a rotation matrix is formed inside the right-hand side.

Density bands
-------------
The Vallado table is exponential inside each band but its *value* jumps by up to ~1.5e-5
(relative) at the band edges. An adaptive integrator steps over such jumps without noticing
(measured: a plain absolute DOP853 propagation of the e = 0.2 test orbit is off by ~1e-3 m in the
relative position after 2000 s at rtol 1e-12, converging only as max_step -> 0). The truth
therefore ends an integration segment at every band crossing of either spacecraft (terminal
events on the altitude) and restarts there; within a segment each spacecraft's density is its
band's exponential, continued smoothly past the edge for the stage points of the last step (see
:class:`_BandedDensity`). With this, the drag case converges like the smooth ones.

Tolerances and accuracy
-----------------------
DOP853 with ``rtol = 1e-12`` (attitude states ``rtol / 10``) and absolute tolerances scaled with
rtol per state block (``_default_atol``). On the library test's scenario (e = 0.2, perigee
6621 km, i = 10 deg, 2000 s, J2 + drag + gravity-gradient and drag torques + control force and
torque), rtol 1e-12 against rtol 3e-14: relative position <= 2e-10 m, relative velocity
<= 3e-13 m/s, relative attitude <= 2e-11 rad, relative rate <= 5e-13 rad/s; ~1 s per run
(centre-of-pressure offsets of 1-2 mm).

Conditioning: with centimetre offsets (e.g. cp_f = (0.01, -0.02, 0.03) m) the drag torque near
perigee (~2e-4 N m on a 0.003 kg m^2 axis) makes the follower's attitude motion unstable there:
an initial attitude error grows ~3e6-fold over the 2000 s and a 1e-12 rad/s rate error becomes
1.4e-4 rad. Any integrator, this one included, then loses attitude accuracy in proportion: the
truth is good to ~5e-7 rad at rtol 1e-12 and ~1e-8 to 1e-7 rad at rtol 1e-13, the double-precision
floor for that case. Compare to 1e-6 rad only where the scenario is well conditioned.

Leader modes
------------
``leader_mode="free"``: the leader feels the same perturbations as the follower.
``leader_mode="controlled"``: the leader flies a pure two-body orbit (its perturbations are
cancelled by its own thrust through its centre of mass); the follower still feels everything.
The leader's *non-central* acceleration (which tilts its LVLH frame about e_r) is then zero.

``leader_attitude="rigid"``: propagated as a rigid body under its torques (gravity gradient, drag
torque); ``"lvlh"``: the leader body frame is the leader's LVLH frame; ``"inertial"``: constant
``leader_q0``, zero rate.

Drag torque is a force acting at an offset centre of pressure; it is computed from the physical
drag force whenever ``drag_torque=True`` (independent of the translational ``drag`` switch, and
also for a "controlled" leader, whose thrust cancels the drag *force* through its centre of mass
but not its torque).

Conventions
-----------
* ``q_ab``: attitude of frame b relative to frame a, ``q = [eta, eps]`` (scalar first), Hamilton
  product; ``R(q) = I + 2 eta S(eps) + 2 S(eps)^2`` maps b-coordinates to a-coordinates.
* LVLH of the leader: ``x = e_r = r/|r|``, ``z = e_h = h/|h|`` (``h = r x v``),
  ``y = e_theta = e_h x e_r``; ``R^i_l = [e_r e_theta e_h]`` (columns).
* The LVLH frame's inertial angular velocity (derived for an osculating frame):
  ``Omega = (r a_h / h) e_r + (h / r^2) e_h``, with ``a_h = a_nc . e_h`` the out-of-plane part of
  the leader's non-central acceleration. Derivation: ``h_dot = r x a_nc = r a_theta e_h
  - r a_h e_theta`` so ``e_h_dot = -(r a_h/h) e_theta = Omega x e_h`` gives ``Omega_r = r a_h/h``,
  ``Omega_theta = 0``; ``e_r_dot = (h/r^2) e_theta = Omega x e_r`` gives ``Omega_h = h/r^2``.
* Relative position ``p = R^l_i (r_f - r_l)`` [m]; relative velocity = time derivative of ``p``'s
  LVLH components, ``v = R^l_i (dv - Omega x dr)`` [m/s].
* Relative attitude ``q_r = conj(q_il) (x) q_if`` (``R(q_r) = R^{lb}_{fb}``); relative rate
  ``w_r = w_f - R(q_r)^T w_l`` [rad/s] in follower body axes.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.integrate import solve_ivp

from formation_env.constants import J2_EARTH, MU_EARTH, OMEGA_EARTH, R_EARTH
from formation_env.dynamics.atmosphere import density as _library_density

__all__ = [
    "accel_central",
    "accel_drag",
    "accel_j2",
    "accel_j3",
    "attitude_angle",
    "dcm_to_quat",
    "differential_central_gravity",
    "drag_force_per_cda",
    "gravity_gradient_torque",
    "inertial_from_relative",
    "j2_energy",
    "kepler_period",
    "kepler_to_rv",
    "lvlh_basis",
    "lvlh_rate",
    "propagate_truth",
    "quat_conj",
    "quat_mul",
    "quat_to_dcm",
    "relative_from_inertial",
    "skew",
    "solve_in_bands",
]

#: Third zonal harmonic, unnormalised: -C30 of EGM-96 (-sqrt(7) * 9.57254e-7), the truth's own copy.
J3_EARTH = -2.53266e-6

_K = np.array([0.0, 0.0, 1.0])  # Earth pole, ECI z
_OMEGA_E_VEC = OMEGA_EARTH * _K  # Earth rotation vector in ECI [rad/s]


# --------------------------------------------------------------------------------------------
# small vector / rotation algebra (written here, independent of the library)
# --------------------------------------------------------------------------------------------
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two (3,) vectors (faster than np.cross for single vectors)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _norm(a: np.ndarray) -> float:
    """Euclidean norm of a (3,) vector."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _dcm_single(q: np.ndarray) -> np.ndarray:
    """R(q) for one quaternion (4,), normalised first: the expanded form of
    ``I + 2 eta S(eps) + 2 S(eps)^2 = (1 - 2|eps|^2) I + 2 eps eps^T + 2 eta S(eps)``."""
    n = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    e0, e1, e2, e3 = q[0] * n, q[1] * n, q[2] * n, q[3] * n
    d = 1.0 - 2.0 * (e1 * e1 + e2 * e2 + e3 * e3)
    return np.array([
        [d + 2.0 * e1 * e1, 2.0 * (e1 * e2 - e0 * e3), 2.0 * (e1 * e3 + e0 * e2)],
        [2.0 * (e1 * e2 + e0 * e3), d + 2.0 * e2 * e2, 2.0 * (e2 * e3 - e0 * e1)],
        [2.0 * (e1 * e3 - e0 * e2), 2.0 * (e2 * e3 + e0 * e1), d + 2.0 * e3 * e3],
    ])


def _lvlh_single(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^i_l = [e_r e_theta e_h] for one state (see :func:`lvlh_basis`)."""
    e_r = r / _norm(r)
    h = _cross(r, v)
    e_h = h / _norm(h)
    return np.column_stack([e_r, _cross(e_h, e_r), e_h])


def _j2_single(r: np.ndarray) -> np.ndarray:
    """:func:`accel_j2` for one (3,) position."""
    r2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    z = r[2]
    c = -1.5 * MU_EARTH * J2_EARTH * R_EARTH**2 / r2**2.5
    a = (c * (1.0 - 5.0 * z * z / r2)) * r
    a[2] += 2.0 * c * z
    return a


def skew(a) -> np.ndarray:
    """Skew-symmetric matrix S(a) with S(a) b = a x b; a (..., 3) -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    s = np.zeros((*a.shape[:-1], 3, 3))
    s[..., 0, 1], s[..., 0, 2] = -a[..., 2], a[..., 1]
    s[..., 1, 0], s[..., 1, 2] = a[..., 2], -a[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -a[..., 1], a[..., 0]
    return s


def quat_mul(p, q) -> np.ndarray:
    """Hamilton product p (x) q of scalar-first quaternions, (..., 4) x (..., 4) -> (..., 4)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    p0, pv = p[..., :1], p[..., 1:]
    q0, qv = q[..., :1], q[..., 1:]
    scalar = p0 * q0 - np.sum(pv * qv, axis=-1, keepdims=True)
    vector = p0 * qv + q0 * pv + np.cross(pv, qv)
    return np.concatenate([scalar, vector], axis=-1)


def quat_conj(q) -> np.ndarray:
    """Conjugate [eta, -eps] of a scalar-first quaternion, (..., 4)."""
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def quat_to_dcm(q) -> np.ndarray:
    """R(q) = I + 2 eta S(eps) + 2 S(eps)^2, (..., 4) -> (..., 3, 3).

    For q = q_ab, R maps b-coordinates to a-coordinates. The formula is applied as written (no
    normalisation); pass a unit quaternion.
    """
    q = np.asarray(q, dtype=float)
    eta = q[..., 0, None, None]
    s = skew(q[..., 1:])
    return np.eye(3) + 2.0 * eta * s + 2.0 * s @ s


def _dcm_to_quat_single(R: np.ndarray) -> np.ndarray:
    """Shepperd's method for one (3, 3) rotation matrix; returns the quaternion with eta >= 0."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        eta = 0.5 * math.sqrt(1.0 + tr)
        f = 0.25 / eta
        q = [eta, (R[2, 1] - R[1, 2]) * f, (R[0, 2] - R[2, 0]) * f, (R[1, 0] - R[0, 1]) * f]
    elif k == 1:
        e1 = 0.5 * math.sqrt(1.0 + 2.0 * R[0, 0] - tr)
        f = 0.25 / e1
        q = [(R[2, 1] - R[1, 2]) * f, e1, (R[0, 1] + R[1, 0]) * f, (R[0, 2] + R[2, 0]) * f]
    elif k == 2:
        e2 = 0.5 * math.sqrt(1.0 + 2.0 * R[1, 1] - tr)
        f = 0.25 / e2
        q = [(R[0, 2] - R[2, 0]) * f, (R[0, 1] + R[1, 0]) * f, e2, (R[1, 2] + R[2, 1]) * f]
    else:
        e3 = 0.5 * math.sqrt(1.0 + 2.0 * R[2, 2] - tr)
        f = 0.25 / e3
        q = [(R[1, 0] - R[0, 1]) * f, (R[0, 2] + R[2, 0]) * f, (R[1, 2] + R[2, 1]) * f, e3]
    q = np.array(q)
    return -q if q[0] < 0.0 else q


def dcm_to_quat(R) -> np.ndarray:
    """Inverse of :func:`quat_to_dcm` (Shepperd), (..., 3, 3) -> (..., 4), eta >= 0."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    out = np.array([_dcm_to_quat_single(m) for m in flat])
    return out.reshape(*R.shape[:-2], 4)


def attitude_angle(q1, q2) -> np.ndarray:
    """Rotation angle [rad] between two attitudes, insensitive to quaternion sign; (..., 4).

    The angle of ``conj(q1) (x) q2``: ``2 atan2(|eps|, |eta|)`` (inputs are normalised first).
    """
    q1 = np.asarray(q1, dtype=float)
    q2 = np.asarray(q2, dtype=float)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    q2 = q2 / np.linalg.norm(q2, axis=-1, keepdims=True)
    d = quat_mul(quat_conj(q1), q2)
    return 2.0 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))


# --------------------------------------------------------------------------------------------
# forces and torques (single-state versions used in the right-hand side)
# --------------------------------------------------------------------------------------------
def accel_central(r: np.ndarray) -> np.ndarray:
    """Point-mass gravity -mu r / |r|^3 [m/s^2]; r (3,) [m]."""
    rn = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    return (-MU_EARTH / rn**3) * r


def differential_central_gravity(r_l: np.ndarray, dr: np.ndarray) -> np.ndarray:
    """Cancellation-free ``g(r_l + dr) - g(r_l)`` for point-mass gravity [m/s^2]; (3,), (3,).

    With ``r_f = r_l + dr``: ``g(r_f) - g(r_l) = -(mu/r_f^3) [dr - (r_f^3/r_l^3 - 1) r_l]``, and
    ``r_f^2/r_l^2 = 1 + x`` with ``x = dr.(2 r_l + dr) / r_l^2`` (exact, no cancellation). Then with
    ``s = sqrt(1 + x)``: ``s^3 - 1 = x (2 + x + s) / (1 + s)``, again without cancellation.
    """
    rl2 = r_l[0] * r_l[0] + r_l[1] * r_l[1] + r_l[2] * r_l[2]
    x = (dr[0] * (2.0 * r_l[0] + dr[0]) + dr[1] * (2.0 * r_l[1] + dr[1])
         + dr[2] * (2.0 * r_l[2] + dr[2])) / rl2
    s = math.sqrt(1.0 + x)
    f = x * (2.0 + x + s) / (1.0 + s)  # (r_f / r_l)^3 - 1
    rf3 = (rl2 * (1.0 + x)) ** 1.5
    return (-MU_EARTH / rf3) * (dr - f * r_l)


def accel_j2(r) -> np.ndarray:
    """J2 acceleration [m/s^2], r (..., 3) ECI [m].

    ``a = -(3 mu J2 R_E^2 / (2 r^5)) [(1 - 5 z^2/r^2) r + 2 z k]`` = ``-grad Phi`` with
    ``Phi = (mu J2 R_E^2 / (2 r^3)) (3 z^2/r^2 - 1)`` (see :func:`j2_energy`).
    """
    r = np.asarray(r, dtype=float)
    r2 = np.sum(r * r, axis=-1, keepdims=True)
    z = r[..., 2:3]
    c = -1.5 * MU_EARTH * J2_EARTH * R_EARTH**2 / r2**2.5
    a = c * (1.0 - 5.0 * z * z / r2) * r
    a[..., 2:3] += c * 2.0 * z
    return a


def accel_j3(r) -> np.ndarray:
    """J3 acceleration [m/s^2], r (..., 3) ECI [m], in Vallado's component form::

        a_x = -(5 J3 mu R^3 / (2 r^7)) x (3 z - 7 z^3 / r^2),   a_y: the same with y,
        a_z = -(5 J3 mu R^3 / (2 r^7)) (6 z^2 - 7 z^4 / r^2 - 3 r^2 / 5),

    ``-grad Phi`` with ``Phi = (mu J3 R_E^3 / (2 r^4)) (5 z^3 / r^3 - 3 z / r)``, i.e.
    ``(mu / r) J3 (R_E / r)^3 P3(z / r)``, the J3 term of the potential energy.
    """
    r = np.asarray(r, dtype=float)
    r2 = np.sum(r * r, axis=-1, keepdims=True)
    z = r[..., 2:3]
    c = -2.5 * J3_EARTH * MU_EARTH * R_EARTH**3 / r2**3.5
    a = c * (3.0 * z - 7.0 * z**3 / r2) * r
    a[..., 2:3] = c * (6.0 * z**2 - 7.0 * z**4 / r2 - 0.6 * r2)
    return a


def drag_force_per_cda(r, v, density: Callable) -> np.ndarray:
    """Drag force divided by Cd*A [N/m^2]: ``-rho(h) |u| u / 2``, ``u = v - omega_E k x r``.

    r, v (..., 3) ECI [m], [m/s]; h = |r| - R_E; density: callable h [m] -> rho [kg/m^3].
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    u = v - np.cross(_OMEGA_E_VEC, r)
    h = np.linalg.norm(r, axis=-1, keepdims=True) - R_EARTH
    rho = np.asarray(density(h), dtype=float)
    return -0.5 * rho * np.linalg.norm(u, axis=-1, keepdims=True) * u


def accel_drag(r, v, cd_area_over_mass, density: Callable | None = None) -> np.ndarray:
    """Drag acceleration [m/s^2] ``-rho Cd A / m |u| u / 2`` (co-rotating air); (..., 3)."""
    density = _library_density if density is None else density
    return cd_area_over_mass * drag_force_per_cda(r, v, density)


def gravity_gradient_torque(r_b: np.ndarray, J: np.ndarray) -> np.ndarray:
    """Gravity-gradient torque ``3 mu / |r|^5 (r_b x J r_b)`` [N m]; r_b (3,) body axes [m]."""
    rn2 = r_b[0] * r_b[0] + r_b[1] * r_b[1] + r_b[2] * r_b[2]
    return (3.0 * MU_EARTH / rn2**2.5) * _cross(r_b, J @ r_b)


def j2_energy(r, v) -> np.ndarray:
    """Specific energy conserved under point mass + J2 [J/kg]; r, v (..., 3) -> (...).

    ``E = v^2/2 - mu/r + Phi_J2``, ``Phi_J2 = (mu J2 R_E^2 / (2 r^3)) (3 z^2/r^2 - 1)``; i.e.
    ``E = v^2/2 - V`` with the geopotential ``V = mu/r [1 - J2 (R_E/r)^2 P2(z/r)]``.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    rn = np.linalg.norm(r, axis=-1)
    z = r[..., 2]
    phi = MU_EARTH * J2_EARTH * R_EARTH**2 / (2.0 * rn**3) * (3.0 * z * z / rn**2 - 1.0)
    return 0.5 * np.sum(v * v, axis=-1) - MU_EARTH / rn + phi


# --------------------------------------------------------------------------------------------
# LVLH frame and relative state
# --------------------------------------------------------------------------------------------
def lvlh_basis(r, v) -> np.ndarray:
    """R^i_l = [e_r e_theta e_h] (columns), LVLH -> ECI; r, v (..., 3) -> (..., 3, 3)."""
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    e_r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    h = np.cross(r, v)
    e_h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    e_t = np.cross(e_h, e_r)
    return np.stack([e_r, e_t, e_h], axis=-1)


def lvlh_rate(r, v, a_nc=None) -> tuple[np.ndarray, np.ndarray]:
    """Inertial angular velocity of the osculating LVLH frame [rad/s].

    r, v (..., 3) leader ECI state; a_nc (..., 3): the leader's non-central acceleration in ECI
    (J2 + drag + any thrust; None = zero). Returns ``(Omega_eci, Omega_lvlh)``, each (..., 3),
    with ``Omega_lvlh = [r a_h / h, 0, h / r^2]``.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    B = lvlh_basis(r, v)
    rn = np.linalg.norm(r, axis=-1)
    hn = np.linalg.norm(np.cross(r, v), axis=-1)
    a_h = np.zeros_like(rn) if a_nc is None else np.sum(np.asarray(a_nc) * B[..., 2], axis=-1)
    w_lvlh = np.stack([rn * a_h / hn, np.zeros_like(rn), hn / rn**2], axis=-1)
    w_eci = np.einsum("...ij,...j->...i", B, w_lvlh)
    return w_eci, w_lvlh


def _leader_nc_accel(r_l, v_l, *, leader_mode, j2, drag, m_l, cd_area_l, density, j3=False):
    """The leader's non-central acceleration (ECI, (..., 3)) implied by the model switches."""
    r_l = np.asarray(r_l, dtype=float)
    a = np.zeros_like(r_l)
    if leader_mode == "controlled":
        return a  # its control cancels every perturbation: pure two-body motion
    if leader_mode != "free":
        raise ValueError(f"leader_mode must be 'free' or 'controlled', not {leader_mode!r}")
    if j2:
        a = a + accel_j2(r_l)
    if j3:
        a = a + accel_j3(r_l)
    if drag:
        if m_l is None:
            raise ValueError("m_l is required for a free leader with drag")
        density = _library_density if density is None else density
        a = a + accel_drag(r_l, v_l, cd_area_l / m_l, density)
    return a


def relative_from_inertial(
    leader_rv,
    follower_rv,
    *,
    q_il=None,
    w_l=None,
    q_if=None,
    w_f=None,
    leader_mode="free",
    j2=True,
    drag=True,
    m_l=None,
    cd_area_l=2.2,
    density=None,
    leader_accel=None,
) -> dict:
    """Relative state of the follower in the leader's LVLH frame.

    Parameters
    ----------
    leader_rv, follower_rv : (..., 6) ECI position [m] and velocity [m/s].
    q_il, w_l, q_if, w_f : optional (..., 4) / (..., 3) attitudes and body rates [rad/s]; when all
        four are given the relative attitude is returned too.
    leader_mode, j2, drag, m_l [kg], cd_area_l [m^2], density : define the leader's non-central
        acceleration (needed for the x component of the LVLH rate), as in :func:`propagate_truth`.
    leader_accel : (..., 3) the leader's non-central ECI acceleration [m/s^2]; overrides the above.

    Returns
    -------
    dict with "p" (..., 3) [m] and "v" (..., 3) [m/s] in LVLH components; and, with attitudes,
    "q_r" = conj(q_il) (x) q_if (..., 4) and "w_r" = w_f - R(q_r)^T w_l (..., 3) [rad/s].
    """
    lrv = np.asarray(leader_rv, dtype=float)
    frv = np.asarray(follower_rv, dtype=float)
    r_l, v_l = lrv[..., :3], lrv[..., 3:]
    dr = frv[..., :3] - r_l
    dv = frv[..., 3:] - v_l
    return _relative(r_l, v_l, dr, dv, q_il, w_l, q_if, w_f, leader_accel, leader_mode=leader_mode,
                     j2=j2, drag=drag, m_l=m_l, cd_area_l=cd_area_l, density=density)


def _relative(r_l, v_l, dr, dv, q_il, w_l, q_if, w_f, leader_accel, **model) -> dict:
    """Shared body of :func:`relative_from_inertial` working on the ECI offset dr, dv."""
    a_nc = _leader_nc_accel(r_l, v_l, **model) if leader_accel is None else leader_accel
    B = lvlh_basis(r_l, v_l)
    w_eci, _ = lvlh_rate(r_l, v_l, a_nc)
    p = np.einsum("...ji,...j->...i", B, dr)
    v = np.einsum("...ji,...j->...i", B, dv - np.cross(w_eci, dr))
    out = {"p": p, "v": v}
    if q_il is not None and q_if is not None and w_l is not None and w_f is not None:
        q_r = quat_mul(quat_conj(q_il), q_if)
        R_r = quat_to_dcm(q_r / np.linalg.norm(q_r, axis=-1, keepdims=True))
        out["q_r"] = q_r
        out["w_r"] = np.asarray(w_f) - np.einsum("...ji,...j->...i", R_r, np.asarray(w_l))
    return out


def inertial_from_relative(
    leader_rv,
    p,
    v,
    *,
    leader_mode="free",
    j2=True,
    drag=True,
    m_l=None,
    cd_area_l=2.2,
    density=None,
    leader_accel=None,
) -> np.ndarray:
    """Follower ECI state (..., 6) from its LVLH position p [m] and velocity v [m/s].

    Inverse of :func:`relative_from_inertial`: ``dr = R^i_l p``, ``dv = R^i_l v + Omega x dr``,
    with the LVLH rate Omega consistent with the leader's mode and perturbations (same keywords as
    :func:`relative_from_inertial`).
    """
    lrv = np.asarray(leader_rv, dtype=float)
    r_l, v_l = lrv[..., :3], lrv[..., 3:]
    a_nc = (_leader_nc_accel(r_l, v_l, leader_mode=leader_mode, j2=j2, drag=drag, m_l=m_l,
                             cd_area_l=cd_area_l, density=density)
            if leader_accel is None else leader_accel)
    B = lvlh_basis(r_l, v_l)
    w_eci, _ = lvlh_rate(r_l, v_l, a_nc)
    dr = np.einsum("...ij,...j->...i", B, np.asarray(p, dtype=float))
    dv = np.einsum("...ij,...j->...i", B, np.asarray(v, dtype=float)) + np.cross(w_eci, dr)
    return np.concatenate([r_l + dr, v_l + dv], axis=-1)


# --------------------------------------------------------------------------------------------
# orbit helpers
# --------------------------------------------------------------------------------------------
def kepler_to_rv(a, e, i, raan, argp, nu) -> np.ndarray:
    """ECI state (6,) [m, m/s] from classical elements (a [m], e, angles [rad], true anomaly)."""
    p = a * (1.0 - e * e)
    rn = p / (1.0 + e * math.cos(nu))
    r_pf = rn * np.array([math.cos(nu), math.sin(nu), 0.0])
    v_pf = math.sqrt(MU_EARTH / p) * np.array([-math.sin(nu), e + math.cos(nu), 0.0])

    def rot3(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def rot1(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    Q = rot3(raan) @ rot1(i) @ rot3(argp)  # perifocal -> ECI
    return np.concatenate([Q @ r_pf, Q @ v_pf])


def kepler_period(a) -> float:
    """Two-body period [s] for semi-major axis a [m]."""
    return 2.0 * math.pi * math.sqrt(a**3 / MU_EARTH)


# --------------------------------------------------------------------------------------------
# density bands
# --------------------------------------------------------------------------------------------
#: Base altitudes [km] of the bands of Vallado's piecewise-exponential table (4th ed., Table 8-4),
#: the model behind the default density. Only the band *edges* are taken from here (to stop the
#: integration at them); the density values always come from the density callable.
_BAND_BASES_KM = (0, 25, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 130, 140, 150, 180, 200, 250,
                  300, 350, 400, 450, 500, 600, 700, 800, 900, 1000)


class _BandedDensity:
    """A density callable seen as a chain of exponential bands (see "Density bands" above).

    Bands are ``[low, high)`` between the edges of ``_BAND_BASES_KM`` (the lowest one open
    below, the highest open above). For a body held in band k, :meth:`rho` returns the callable's
    value inside the band and the band's own exponential ``exp(c0 + c1 (h - h_ref))`` (fitted to
    the callable, exact to ~1e-14) outside it, so that the right-hand side stays smooth for the
    stage points a step puts beyond the edge before the crossing event stops it.

    If the callable is not exponential on these bands (checked at six points per band to 1e-9,
    e.g. a user-supplied model) ``enabled`` is False and the callable is used as it is.
    """

    def __init__(self, density: Callable):
        self.density = density
        self.edges = np.array(_BAND_BASES_KM[1:], dtype=float) * 1e3  # interior edges [m]
        self.lows = np.concatenate([[-np.inf], self.edges])
        self.highs = np.concatenate([self.edges, [np.inf]])
        self.h_ref, self.log_ref, self.slope = [], [], []
        self.enabled = True
        for lo, hi in zip(self.lows, self.highs):
            a = lo if np.isfinite(lo) else 0.0
            b = hi if np.isfinite(hi) else lo + 1000e3
            h1, h2 = a + 0.25 * (b - a), a + 0.75 * (b - a)
            r1, r2 = float(density(h1)), float(density(h2))
            if not (np.isfinite(r1) and np.isfinite(r2) and r1 > 0.0 and r2 > 0.0):
                self.enabled = False
                return
            self.h_ref.append(h1)
            self.log_ref.append(math.log(r1))
            self.slope.append((math.log(r2) - math.log(r1)) / (h2 - h1))
            k = len(self.h_ref) - 1
            for h in (a + 1e-3, a + 0.1 * (b - a), 0.5 * (a + b), b - 1e-3):
                if abs(float(density(h)) / self._fit(k, h) - 1.0) > 1e-9:
                    self.enabled = False
                    return

    def _fit(self, k: int, h: float) -> float:
        return math.exp(self.log_ref[k] + self.slope[k] * (h - self.h_ref[k]))

    def band_of(self, h: float) -> int:
        """Index of the band holding altitude h [m] (bands are [low, high))."""
        return int(np.searchsorted(self.edges, h, side="right"))

    def rho(self, k: int, h: float) -> float:
        """Density [kg/m^3] at h [m] for a body held in band k (smoothly continued outside)."""
        if self.lows[k] <= h < self.highs[k]:
            return float(self.density(h))
        return self._fit(k, h)


def solve_in_bands(rhs, t_eval, y0, banded, band, positions, **solve_kw):
    """``solve_ivp(rhs, ..., method="DOP853")`` restarted at every density-band crossing.

    ``band`` is a list with the current band index of each body (see :class:`_BandedDensity`);
    ``rhs`` reads it (through ``banded.rho(band[k], h)``) and this function updates it in place
    at each crossing. ``positions[k]`` maps the state y to body k's ECI position (3,) [m], or is
    None for a body whose density is not watched. Each segment ends with a terminal event at the
    lower or upper edge of a watched body's current band (altitude ``|r| - R_E``); the next one
    starts there with that body moved to the neighbouring band. ``solve_kw`` (rtol, atol, ...)
    go to :func:`scipy.integrate.solve_ivp`; the initial state is at ``t_eval[0]``.

    Returns ``(Y, nfev, n_segments)``: the states (len(t_eval), n_state) at t_eval, the number
    of right-hand-side evaluations and of integration segments.
    """

    def band_events():
        """Terminal events at the edges of the current bands; list of (event, body, step)."""
        out = []
        for who, pos in enumerate(positions):
            if pos is None:
                continue
            for step, edge in ((-1, banded.lows[band[who]]), (+1, banded.highs[band[who]])):
                if not np.isfinite(edge):
                    continue

                def event(_t, y, pos=pos, edge=edge):
                    return _norm(pos(y)) - R_EARTH - edge

                event.terminal = True
                event.direction = float(step)
                out.append((event, who, step))
        return out

    t_eval = np.asarray(t_eval, dtype=float)
    t_cur, y_cur = float(t_eval[0]), np.asarray(y0, dtype=float)
    chunks, n_done, nfev, n_seg = [], 0, 0, 0
    while n_done < len(t_eval):
        evs = band_events()
        sol = solve_ivp(rhs, (t_cur, t_eval[-1]), y_cur, method="DOP853", t_eval=t_eval[n_done:],
                        events=[e for e, _, _ in evs] or None, **solve_kw)
        if sol.status < 0:
            raise RuntimeError(f"truth propagation failed: {sol.message}")
        nfev += sol.nfev
        n_seg += 1
        t_seg = np.asarray(sol.t, dtype=float)  # may be an empty list if no t_eval in segment
        chunks.append(np.asarray(sol.y, dtype=float).reshape(y_cur.size, t_seg.size))
        n_done += t_seg.size
        if sol.status == 0:
            break
        fired = [(te[0], i) for i, te in enumerate(sol.t_events) if te.size]
        t_ev, i = min(fired)
        t_cur, y_cur = float(t_ev), sol.y_events[i][0]
        band[evs[i][1]] += evs[i][2]
        if n_seg > 100_000:
            raise RuntimeError("truth propagation: too many density-band crossings")
    return np.concatenate(chunks, axis=1).T, nfev, n_seg


# --------------------------------------------------------------------------------------------
# propagation
# --------------------------------------------------------------------------------------------
#: Attitude states (quaternions, rates) are integrated with rtol and atol scaled by this factor.
_ATTITUDE_TOL_FACTOR = 0.1
#: scipy's smallest accepted rtol is 100 eps; stay just above it.
_RTOL_FLOOR = 2.3e-14


def propagate_truth(
    *,
    leader_rv0,
    follower_rv0,
    leader_q0,
    leader_w0,
    follower_q0,
    follower_w0,
    t_eval,
    m_l,
    m_f,
    J_l,
    J_f,
    leader_mode="free",
    leader_attitude="rigid",
    j2=True,
    drag=True,
    gravity_gradient=True,
    drag_torque=False,
    j3=False,
    cd_area_l=2.2,
    cd_area_f=2.2,
    cp_l=(0, 0, 0),
    cp_f=(0, 0, 0),
    force=(0, 0, 0),
    force_frame="lvlh",
    torque=(0, 0, 0),
    density=None,
    rtol=1e-12,
    atol=None,
) -> dict:
    """Propagate leader and follower in ECI and form the relative state.

    Parameters
    ----------
    leader_rv0, follower_rv0 : (6,) ECI position [m] and velocity [m/s] at ``t_eval[0]``.
    leader_q0, follower_q0 : (4,) q_il, q_if (body relative to ECI, scalar first).
    leader_w0, follower_w0 : (3,) inertial body rates in own body axes [rad/s].
    t_eval : (n,) output times [s], increasing; the initial state is at ``t_eval[0]``.
    m_l, m_f : masses [kg]; J_l, J_f : (3, 3) inertia matrices [kg m^2].
    leader_mode : "free" | "controlled" (two-body leader; the follower feels everything).
    leader_attitude : "rigid" | "lvlh" | "inertial" (leader_q0/leader_w0 ignored for "lvlh";
        for "inertial" q_il = leader_q0 and w_l = 0).
    j2, drag, j3 : translational perturbation switches.
    gravity_gradient, drag_torque : torque switches (both spacecraft, where propagated).
    cd_area_l, cd_area_f : Cd * A [m^2]. cp_l, cp_f : (3,) centre of pressure in body axes [m].
    force : (3,) constant follower control force [N], in "lvlh" or "body" axes (``force_frame``).
    torque : (3,) constant follower control torque [N m] in follower body axes.
    density : callable h [m] -> rho [kg/m^3]; default the library's Vallado table.
    rtol : DOP853 relative tolerance (float) of the translational states; the attitude states use
        rtol / 10 (floored at 2.3e-14). atol : scalar or (n_state,) absolute tolerance, state
        order ``[r_l, v_l, dr, dv, q_if, w_f, (q_il, w_l)]``; the default scales with rtol per
        block (see ``_default_atol``).

    Returns
    -------
    dict of arrays over t_eval: "t" (n,); "p", "v" (n, 3) LVLH relative position [m] and velocity
    [m/s]; "q_r" (n, 4), "w_r" (n, 3) [rad/s]; ECI "r_l", "v_l", "r_f", "v_f" (n, 3); "q_il",
    "q_if" (n, 4); "w_l", "w_f" (n, 3) [rad/s]; plus "nfev" and "n_segments" (ints: right-hand
    side evaluations, integration segments between density-band crossings).
    """
    if leader_mode not in ("free", "controlled"):
        raise ValueError(f"leader_mode must be 'free' or 'controlled', not {leader_mode!r}")
    if leader_attitude not in ("rigid", "lvlh", "inertial"):
        raise ValueError(f"unknown leader_attitude {leader_attitude!r}")
    if force_frame not in ("lvlh", "body"):
        raise ValueError(f"force_frame must be 'lvlh' or 'body', not {force_frame!r}")
    density = _library_density if density is None else density
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size < 2 or np.any(np.diff(t_eval) <= 0.0):
        raise ValueError("t_eval must be 1-D, strictly increasing, with at least two times")
    lrv0 = np.asarray(leader_rv0, dtype=float)
    frv0 = np.asarray(follower_rv0, dtype=float)
    J_l = np.asarray(J_l, dtype=float)
    J_f = np.asarray(J_f, dtype=float)
    J_l_inv, J_f_inv = np.linalg.inv(J_l), np.linalg.inv(J_f)
    cp_l = np.asarray(cp_l, dtype=float)
    cp_f = np.asarray(cp_f, dtype=float)
    force = np.asarray(force, dtype=float)
    torque = np.asarray(torque, dtype=float)
    has_force = bool(np.any(force != 0.0))
    free = leader_mode == "free"
    rigid_leader = leader_attitude == "rigid"
    kl, kf = cd_area_l / m_l, cd_area_f / m_f  # [m^2/kg]

    # which bodies need the atmosphere, and the density bands they are held in
    need_rho = [(drag and free) or (drag_torque and rigid_leader), drag or drag_torque]
    banded = _BandedDensity(density) if any(need_rho) else None
    split = [bool(n and banded is not None and banded.enabled) for n in need_rho]
    r_f0 = frv0[:3]
    band = [banded.band_of(float(np.linalg.norm(r)) - R_EARTH) if s else -1
            for s, r in zip(split, (lrv0[:3], r_f0))]

    def drag_f(who, r, v):
        """Drag force per Cd*A [N/m^2] on body ``who`` (0 leader, 1 follower), single state."""
        u = v - np.array([-OMEGA_EARTH * r[1], OMEGA_EARTH * r[0], 0.0])
        h = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) - R_EARTH
        rho = banded.rho(band[who], h) if split[who] else float(density(h))
        return (-0.5 * rho * math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])) * u

    def torques(q, r, fd_cda, cp, cda, J):
        """External torque [N m] in body axes on a body at ECI position r with attitude q."""
        tau = np.zeros(3)
        if gravity_gradient or drag_torque:
            R = _dcm_single(q)  # body -> ECI
            if gravity_gradient:
                tau = tau + gravity_gradient_torque(R.T @ r, J)
            if drag_torque:
                tau = tau + _cross(cp, cda * (R.T @ fd_cda))
        return tau

    def qdot(q, w):
        """Quaternion kinematics 1/2 q (x) [0, w], w in body axes."""
        return 0.5 * np.array([
            -q[1] * w[0] - q[2] * w[1] - q[3] * w[2],
            q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
            q[0] * w[1] + q[3] * w[0] - q[1] * w[2],
            q[0] * w[2] + q[1] * w[1] - q[2] * w[0],
        ])

    def rhs(_t, y):
        r_l, v_l, dr, dv = y[0:3], y[3:6], y[6:9], y[9:12]
        q_f, w_f = y[12:16], y[16:19]
        r_f, v_f = r_l + dr, v_l + dv
        fd_l = drag_f(0, r_l, v_l) if need_rho[0] else None
        fd_f = drag_f(1, r_f, v_f) if need_rho[1] else None

        # non-central accelerations [m/s^2], ECI; a "controlled" leader's are cancelled
        ap_f = np.zeros(3)
        ap_l = np.zeros(3)
        if j2:
            ap_f = ap_f + _j2_single(r_f)
            if free:
                ap_l = ap_l + _j2_single(r_l)
        if j3:
            ap_f = ap_f + accel_j3(r_f)
            if free:
                ap_l = ap_l + accel_j3(r_l)
        if drag:
            ap_f = ap_f + kf * fd_f
            if free:
                ap_l = ap_l + kl * fd_l
        if has_force:
            if force_frame == "lvlh":
                f_eci = _lvlh_single(r_l, v_l) @ force
            else:
                f_eci = _dcm_single(q_f) @ force
            ap_f = ap_f + f_eci / m_f

        a_l = accel_central(r_l) + ap_l
        a_d = differential_central_gravity(r_l, dr) + (ap_f - ap_l)

        tau_f = torques(q_f, r_f, fd_f, cp_f, cd_area_f, J_f) + torque
        wdot_f = J_f_inv @ (tau_f - _cross(w_f, J_f @ w_f))
        parts = [v_l, a_l, dv, a_d, qdot(q_f, w_f), wdot_f]
        if rigid_leader:
            q_l, w_l = y[19:23], y[23:26]
            tau_l = torques(q_l, r_l, fd_l, cp_l, cd_area_l, J_l)
            parts += [qdot(q_l, w_l), J_l_inv @ (tau_l - _cross(w_l, J_l @ w_l))]
        return np.concatenate(parts)

    y0 = [lrv0[:3], lrv0[3:], frv0[:3] - lrv0[:3], frv0[3:] - lrv0[3:],
          np.asarray(follower_q0, dtype=float), np.asarray(follower_w0, dtype=float)]
    if rigid_leader:
        y0 += [np.asarray(leader_q0, dtype=float), np.asarray(leader_w0, dtype=float)]
    y0 = np.concatenate(y0)
    # attitude blocks (index 12 on) get a 10x tighter tolerance: their local errors add up over
    # ~1e3 steps into the attitude angle (measured 6e-10 rad at 1e-12 without it, 1e-10 with it)
    rtol_vec = np.full(y0.size, float(rtol))
    rtol_vec[12:] = max(_ATTITUDE_TOL_FACTOR * rtol, _RTOL_FLOOR)
    if atol is None:
        atol = _default_atol(y0, rtol, rigid_leader)

    # integrate segment by segment, restarting at each density-band crossing
    def leader_pos(y):
        return y[0:3]

    def follower_pos(y):
        return y[0:3] + y[6:9]

    positions = [leader_pos if split[0] else None, follower_pos if split[1] else None]
    Y, nfev, n_seg = solve_in_bands(rhs, t_eval, y0, banded, band, positions, rtol=rtol_vec,
                                    atol=atol)
    r_l, v_l, dr, dv = Y[:, 0:3], Y[:, 3:6], Y[:, 6:9], Y[:, 9:12]
    q_if, w_f = Y[:, 12:16], Y[:, 16:19]

    model = {"leader_mode": leader_mode, "j2": j2, "drag": drag, "m_l": m_l,
             "cd_area_l": cd_area_l, "density": density, "j3": j3}
    a_nc = _leader_nc_accel(r_l, v_l, **model)
    n = len(t_eval)
    if rigid_leader:
        q_il, w_l = Y[:, 19:23], Y[:, 23:26]
    elif leader_attitude == "lvlh":
        q_il = dcm_to_quat(lvlh_basis(r_l, v_l))
        for k in range(1, n):  # continuous sign along the trajectory
            if q_il[k] @ q_il[k - 1] < 0.0:
                q_il[k] = -q_il[k]
        w_l = lvlh_rate(r_l, v_l, a_nc)[1]
    else:  # inertial
        q_il = np.tile(np.asarray(leader_q0, dtype=float), (n, 1))
        w_l = np.zeros((n, 3))

    rel = _relative(r_l, v_l, dr, dv, q_il, w_l, q_if, w_f, a_nc)
    return {
        "t": t_eval.copy(), "p": rel["p"], "v": rel["v"], "q_r": rel["q_r"], "w_r": rel["w_r"],
        "r_l": r_l, "v_l": v_l, "r_f": r_l + dr, "v_f": v_l + dv,
        "q_il": q_il, "w_l": w_l, "q_if": q_if, "w_f": w_f, "nfev": nfev, "n_segments": n_seg,
    }


def _default_atol(y0: np.ndarray, rtol: float, rigid_leader: bool) -> np.ndarray:
    """Absolute tolerances per state block, proportional to rtol (so tightening rtol tightens all).

    Leader position / velocity: ``rtol * |r_l0|``, ``rtol * |v_l0|`` (the error norm then acts on
    the vectors, components crossing zero are not over-resolved); offset: ``rtol * max(|dr0|, 1 m)``
    and ``rtol * max(|dv0|, 1e-3 s^-1 * max(|dr0|, 1 m))``; quaternions: ``rtol``; rates:
    ``rtol * max(|w0|, 1e-3 rad/s)``.
    """
    rl, vl, dr, dv = (np.linalg.norm(y0[k:k + 3]) for k in (0, 3, 6, 9))
    d_scale = max(dr, 1.0)
    blocks = [
        np.full(3, rtol * rl), np.full(3, rtol * vl),
        np.full(3, rtol * d_scale), np.full(3, rtol * max(dv, 1e-3 * d_scale)),
    ]
    for k in (12, 19) if rigid_leader else (12,):  # attitude blocks: q (4), w (3)
        ra = _ATTITUDE_TOL_FACTOR * rtol
        blocks += [np.full(4, ra), np.full(3, ra * max(np.linalg.norm(y0[k + 4:k + 7]), 1e-3))]
    return np.concatenate(blocks)
