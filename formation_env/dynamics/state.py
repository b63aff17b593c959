"""Building states and mapping them between the relative (LVLH) and inertial (ECI) descriptions."""

from __future__ import annotations

import numpy as np

from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import check_unit_quaternion, quat_conj, quat_mul, quat_to_dcm
from formation_env.dynamics.model import leader_attitude, leader_kinematics
from formation_env.dynamics.orbit import Elements, elements_to_eci

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _vec(a, name, n=3):
    a = np.asarray(a, dtype=float)
    if a.shape[-1:] != (n,):
        raise ValueError(f"{name} must have shape (..., {n}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def make_state(
    leader_r, leader_v, p, v, q_r=IDENTITY, w_r=(0.0, 0.0, 0.0), q_il=IDENTITY, w_l=(0.0, 0.0, 0.0)
):
    """Assemble the state vector(s) (..., 26) from its parts (see :mod:`~.layout`), validated.

    ``leader_r`` [m], ``leader_v`` [m/s] in ECI; ``p`` [m], ``v`` [m/s] in LVLH; ``q_r``
    follower body relative to leader body; ``w_r`` [rad/s] follower body axes; ``q_il``, ``w_l``
    the leader's attitude in ECI and body rate (ignored when the leader is held on LVLH).
    """
    parts = [
        _vec(leader_r, "leader_r"),
        _vec(leader_v, "leader_v"),
        check_unit_quaternion(q_il, "q_il"),
        _vec(w_l, "w_l"),
        _vec(p, "p"),
        _vec(v, "v"),
        check_unit_quaternion(q_r, "q_r"),
        _vec(w_r, "w_r"),
    ]
    shape = np.broadcast_shapes(*(a.shape[:-1] for a in parts))
    return np.concatenate([np.broadcast_to(a, shape + a.shape[-1:]) for a in parts], axis=-1)


def state_from_elements(
    elements: Elements,
    p,
    v,
    q_r=IDENTITY,
    w_r=(0.0, 0.0, 0.0),
    q_il=IDENTITY,
    w_l=(0.0, 0.0, 0.0),
    mu=None,
):
    """A state with the leader placed on ``elements`` (at its true anomaly ``elements.nu``)."""
    r, vel = elements_to_eci(elements) if mu is None else elements_to_eci(elements, mu)
    return make_state(r, vel, p, v, q_r, w_r, q_il, w_l)


def co_moving_velocity(x, prm):
    """The relative velocity v (n, 3) [m/s] that gives the follower the leader's inertial velocity
    at its current offset p: v = -w x p (the transport term; docs/model.md,
    correction 18)."""
    x = np.atleast_2d(x)
    prm = np.broadcast_to(prm, (x.shape[0], L.PARAM_SIZE))
    w = leader_kinematics(x, prm)["w"]
    return -np.cross(w, x[:, L.P])


def follower_inertial(x, prm):
    """The follower's inertial state from relative states x (n, 26).

    Returns a dict: ``r``, ``v`` (n, 3) ECI [m, m/s]; ``q_if`` (n, 4) follower body relative to
    ECI; ``w_f`` (n, 3) inertial rate in follower body axes [rad/s]; and ``q_il``, ``w_l`` the
    leader's attitude and rate (derived from the orbit when it is held on LVLH).
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    prm = np.broadcast_to(prm, (x.shape[0], L.PARAM_SIZE))
    kin = leader_kinematics(x, prm)
    att = leader_attitude(x, prm, kin)
    R_il = kin["R_il"]
    p, v = x[:, L.P], x[:, L.V]
    r_f = x[:, L.R_L] + np.einsum("nij,nj->ni", R_il, p)
    v_f = x[:, L.V_L] + np.einsum("nij,nj->ni", R_il, v + np.cross(kin["w"], p))
    q_if = quat_mul(att["q_il"], x[:, L.Q_R])
    b = np.einsum("nji,nj->ni", quat_to_dcm(x[:, L.Q_R]), att["w_l"])
    return {
        "r": r_f,
        "v": v_f,
        "q_if": q_if,
        "w_f": x[:, L.W_R] + b,
        "q_il": att["q_il"],
        "w_l": att["w_l"],
    }


def relative_from_inertial(
    leader_r, leader_v, follower_r, follower_v, q_if, w_f, prm, q_il=IDENTITY, w_l=(0.0, 0.0, 0.0)
):
    """The relative state(s) (n, 26) from both spacecraft's inertial states (inverse of
    :func:`follower_inertial`). For a leader held on LVLH ``q_il`` and ``w_l`` are ignored."""
    x = make_state(leader_r, leader_v, np.zeros(3), np.zeros(3), IDENTITY, np.zeros(3), q_il, w_l)
    x = np.atleast_2d(x).copy()
    prm = np.broadcast_to(prm, (x.shape[0], L.PARAM_SIZE))
    kin = leader_kinematics(x, prm)
    att = leader_attitude(x, prm, kin)
    R_li = np.swapaxes(kin["R_il"], -1, -2)
    dr = np.atleast_2d(follower_r) - x[:, L.R_L]
    dv = np.atleast_2d(follower_v) - x[:, L.V_L]
    p = np.einsum("nij,nj->ni", R_li, dr)
    x[:, L.P] = p
    x[:, L.V] = np.einsum("nij,nj->ni", R_li, dv) - np.cross(kin["w"], p)
    q_r = quat_mul(quat_conj(att["q_il"]), check_unit_quaternion(q_if, "q_if"))
    x[:, L.Q_R] = q_r
    x[:, L.W_R] = np.atleast_2d(w_f) - np.einsum("nji,nj->ni", quat_to_dcm(q_r), att["w_l"])
    return x
