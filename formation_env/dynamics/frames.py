"""Frames and quaternions: the one convention of the package.

Conventions (docs/model.md, "Frames and conventions"):

* LVLH, the leader's orbit frame F_l: x = e_r (radial), y = e_theta = e_h x e_r (along-track),
  z = e_h (orbit normal, along h = r x v).
* Quaternions are Hamilton products, scalar first: q = [eta, eps]. ``q_ab`` is the attitude of
  frame b relative to frame a; ``R(q_ab) = I + 2 eta S(eps) + 2 S(eps)^2`` maps b-coordinates to
  a-coordinates. Kinematics: ``q_dot = 1/2 q (x) [0; omega_b] = T(q) omega_b`` with omega_b the
  angular velocity of b relative to a, in b axes, and ``T(q) = 1/2 [-eps^T; eta I + S(eps)]``.
* q and -q are the same attitude; the angle between attitudes is ``2 acos(|eta|)``.

All functions are batch-first: a quaternion argument has shape ``(..., 4)``, a vector
``(..., 3)``, and the leading dimensions broadcast.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

#: Tolerance on |q| - 1 for a quaternion to count as unit.
UNIT_TOL = 1e-6


def skew(v):
    """S(v), the cross-product matrix: ``S(a) b = a x b``. ``(..., 3) -> (..., 3, 3)``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


def quat_mul(p, q):
    """Hamilton product ``p (x) q``, scalar first. ``(..., 4), (..., 4) -> (..., 4)``."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], axis=-1)


def quat_conj(q):
    """Conjugate (the inverse of a unit quaternion). ``(..., 4) -> (..., 4)``."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_normalize(q):
    """``q / |q|``. ``(..., 4) -> (..., 4)``."""
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def check_unit_quaternion(q, name="q", tol=UNIT_TOL):
    """Return ``q`` as a float array, or raise ValueError naming ``name`` if it is not unit."""
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (4,):
        raise ValueError(f"{name} must have shape (..., 4) (scalar first), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be finite, got {q}")
    norm = np.linalg.norm(q, axis=-1)
    if np.any(np.abs(norm - 1.0) > tol):
        raise ValueError(
            f"{name} must be a unit quaternion (| |q| - 1 | <= {tol}), got |q| = {norm}"
        )
    return q


def quat_to_dcm(q):
    """R(q) = I + 2 eta S(eps) + 2 S(eps)^2: b-coordinates to a-coordinates for q = q_ab."""
    q = np.asarray(q, dtype=float)
    eta = q[..., 0, None, None]
    s = skew(q[..., 1:])
    return np.eye(3) + 2.0 * eta * s + 2.0 * s @ s


def dcm_to_quat(R):
    """The unit quaternion (eta >= 0) with R(q) = R. ``(..., 3, 3) -> (..., 4)``."""
    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape((*R.shape[:-2], 4))


def quat_T(q):
    """T(q) = 1/2 [-eps^T; eta I + S(eps)]: q_dot = T(q) omega. ``(..., 4) -> (..., 4, 3)``."""
    q = np.asarray(q, dtype=float)
    eta = q[..., 0, None, None]
    top = -q[..., None, 1:]
    bottom = eta * np.eye(3) + skew(q[..., 1:])
    return 0.5 * np.concatenate([top, bottom], axis=-2)


def quat_angle(q):
    """Rotation angle [rad] of q, with the double cover handled: ``2 atan2(|v|, |eta|)`` (the
    same as ``2 acos(|eta| / |q|)``, without acos's loss of precision near 0)."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def quat_to_rotvec(q):
    """Rotation vector [rad] (axis times angle in [0, pi]) of q, with q ~ -q handled."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    scale = np.where(
        s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / np.maximum(q[..., 0], 1e-300)
    )
    return q[..., 1:] * scale[..., None]


def rotvec_to_quat(v):
    """Unit quaternion of a rotation vector [rad]. ``(..., 3) -> (..., 4)``."""
    v = np.asarray(v, dtype=float)
    angle = np.linalg.norm(v, axis=-1)
    half = 0.5 * angle
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half)[..., None], v * k[..., None]], axis=-1)


def rot_x(angle):
    """Active rotation matrix about x by ``angle`` [rad]. ``(...) -> (..., 3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack(
        [np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2
    )


def rot_z(angle):
    """Active rotation matrix about z by ``angle`` [rad]. ``(...) -> (..., 3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


def lvlh_basis(r, v):
    """R^i_l: the LVLH basis [e_r e_theta e_h] as columns in ECI, from ECI r [m], v [m/s].

    ``(..., 3), (..., 3) -> (..., 3, 3)``; ``R^i_l @ x_lvlh`` gives ECI components.
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    e_r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    h = np.cross(r, v)
    e_h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    e_t = np.cross(e_h, e_r)
    return np.stack([e_r, e_t, e_h], axis=-1)
