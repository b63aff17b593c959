"""The guidance field, reward terms and observation of the docking task
(:mod:`formation_env.task.docking` has the geometry, the constraints and the contact).

Guidance (what the reward's velocity and rate terms price, and what the classical baseline
flies), in port-relative coordinates (target body axes), on spheres about the port: along the
sphere toward the port axis at ``min(lateral_gain * range * alpha, lateral_max_speed)`` (alpha
the angle off the axis: this never closes the range), and radially in at ``c f``: ``c =
min(dock_speed + approach_gain * s, speed_fraction * limit(range))``, f the larger of the
corridor factor (1 inside the inner half of the corridor, 0 at its wall, -1 at 1.5 times its
width: backing out) and the hold factor ``(range - 1.2 R) / (0.3 R)`` clipped to [-1, 1] (R the
corridor range): a chaser off the axis holds at 1.2 R and slides around to the axis, then flies
in along it. The velocity it is compared with is the port offset's rate seen from a frame
turning with ``sigma`` times the target's rotation: sigma = 1 within 1.25 R (the chaser flies
with the port's motion), 0 beyond 2.5 R (it ignores a distant target's tumbling). The commanded
rate is ``w_c = -sat(attitude_gain * phi, max_rate)`` (phi the attitude error's rotation
vector, chaser body axes).

Observation (:data:`OBSERVATION`, float32, vectors in chaser body axes, the thrust axes).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from formation_env.dynamics import layout as L
from formation_env.task.docking import (
    Geometry,
    PortState,
    cross,
    mtv,
    norm,
    speed_limit,
)

OBSERVATION = L.Layout("Observation (obs_dim,), float32:")
OBSERVATION.add("delta", 3, "delta / position_scale", "port offset")
OBSERVATION.add("velocity", 3, "v / velocity_scale", "port offset rate (sigma frame)")
OBSERVATION.add("velocity_error", 3, "(v - v_c) / velocity_scale", "guidance error")
OBSERVATION.add("delta_fine", 3, "tanh(delta / fine_position)", "fine port offset")
OBSERVATION.add("velocity_error_fine", 3, "tanh((v - v_c) / fine_velocity)",
                "fine guidance error")
OBSERVATION.add("q_e", 4, "unit", "attitude error conj(q_dock) (x) q_r, eta >= 0")
OBSERVATION.add("w_r", 3, "w_r / rate_scale", "relative angular velocity")
OBSERVATION.add("rate_error", 3, "(w_r - w_c) / rate_scale", "rate guidance error")
OBSERVATION.add("phi_fine", 3, "tanh(phi / fine_angle)", "fine attitude error")
OBSERVATION.add("rate_error_fine", 3, "tanh((w_r - w_c) / fine_rate)", "fine rate error")
OBSERVATION.add("port_axis", 3, "unit", "the target's port axis a_t")
OBSERVATION.add("target_rate", 3, "w_bl / rate_scale", "the target's rotation rel. LVLH")
OBSERVATION.add("corridor", 5, "",
                "s / position_scale, lateral / position_scale, corridor ratio (clipped to 2), "
                "sigma, closing speed / limit (clipped)")
OBSERVATION.add("time_to_go", 1, "(T - t) / T", "time to go to the time limit")
OBS_DIM = OBSERVATION.size
#: The features bounded by ``observation.clip`` (the others lie in [-2, 2]).
CLIPPED = ("delta", "velocity", "velocity_error", "w_r", "rate_error", "target_rate")


def observation_bounds(clip: float):
    """(low, high) float32 of the observation Box."""
    high = np.full(OBS_DIM, 2.0, dtype=np.float32)
    for b in OBSERVATION.blocks:
        if b.name in CLIPPED:
            high[b.start:b.start + b.size] = clip
    return -high, high


def _sat(v, limit):
    """v (n, 3) scaled down to norm <= limit (n,) or a float."""
    n = norm(v)
    k = np.where(n > limit, limit / np.maximum(n, 1e-300), 1.0)
    return v * k[:, None]


class Guidance(NamedTuple):
    """The guidance of n rows: v_c (n, 3) target body axes [m/s], sigma (n,), e_v (n, 3) the
    velocity error (target body axes), w_c (n, 3) chaser body axes [rad/s], e_w (n, 3) the
    rate error, ratio (n,) the corridor ratio lateral / (gate + s tan)."""

    v_c: np.ndarray
    sigma: np.ndarray
    e_v: np.ndarray
    w_c: np.ndarray
    e_w: np.ndarray
    ratio: np.ndarray


def guidance(ps: PortState, g: Geometry, rw) -> Guidance:
    """The :class:`Guidance` of the port states ``ps`` (``rw`` the reward section)."""
    n = ps.s.shape[0]
    rng = np.maximum(ps.range, 1e-12)
    u = ps.delta / rng[:, None]
    cos_a = np.clip(ps.s / rng, -1.0, 1.0)
    alpha = np.arccos(cos_a)
    towards = g.a_t - cos_a[:, None] * u  # along the sphere about the port, toward the axis
    t_norm = norm(towards)
    fallback = np.broadcast_to(_any_perpendicular(g.a_t), (n, 3))
    t_hat = np.where((t_norm > 1e-12)[:, None], towards / np.maximum(t_norm, 1e-300)[:, None],
                     fallback)
    v_t = np.minimum(rw.lateral_gain * rng * alpha, rw.lateral_max_speed)[:, None] * t_hat
    s_pos = np.maximum(ps.s, 0.0)
    c = np.minimum(rw.dock_speed + rw.approach_gain * s_pos,
                   rw.speed_fraction * speed_limit(ps.range, g))
    ratio = np.where(ps.s > 0.0, ps.lateral / (g.gate_lateral + s_pos * g.tan_c), 1e3)
    f_cone = np.clip(2.0 - 2.0 * ratio, -1.0, 1.0)
    f_far = np.clip((ps.range - 1.2 * g.corridor_range) / (0.3 * g.corridor_range), -1.0, 1.0)
    v_c = v_t - (c * np.maximum(f_cone, f_far))[:, None] * u
    sigma = np.clip((2.5 * g.corridor_range - ps.range) / (1.25 * g.corridor_range), 0.0, 1.0)
    e_v = ps.dvel + (1.0 - sigma)[:, None] * cross(ps.w_bl, ps.delta) - v_c
    w_c = -_sat(rw.attitude_gain * ps.phi, rw.max_rate)
    return Guidance(v_c, sigma, e_v, w_c, ps.w_r - w_c, np.minimum(ratio, 1e3))


def _any_perpendicular(a):
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e = np.cross(a, helper)
    return e / np.linalg.norm(e)


def dense_terms(ps: PortState, gd: Guidance, a, rw):
    """The dense reward terms (n, 7) in the order of TERM_NAMES (the terminal term apart) of
    the applied commands a (n, 6) (units of the limits). The time term, -time_weight r_max,
    makes every step cost: with the default 1 no step pays, so hovering at the port never
    beats docking (a first version without it had SAC seeds hover a few cm from the face,
    collecting the kernels, until the time limit)."""
    t = np.empty((ps.s.shape[0], 7))
    t[:, 0] = -rw.velocity_weight * norm(gd.e_v) / rw.velocity_scale
    t[:, 1] = -rw.rate_weight * norm(gd.e_w) / rw.rate_scale
    t[:, 2] = -rw.attitude_weight * ps.theta / np.pi
    (k1, k2), (s1, s2) = rw.range_kernel_weights, rw.range_kernel_scales
    t[:, 3] = k1 * np.exp(-ps.range / s1) + k2 * np.exp(-ps.range / s2)
    (a1, a2), (d1, d2) = rw.attitude_kernel_weights, rw.attitude_kernel_scales_deg
    t[:, 4] = (a1 * np.exp(-ps.theta / np.deg2rad(d1))
               + a2 * np.exp(-ps.theta / np.deg2rad(d2)))
    t[:, 5] = -(rw.force_weight * norm(a[:, :3]) + rw.torque_weight * norm(a[:, 3:]))
    t[:, 6] = -rw.time_weight * rw.max_reward
    return t


def terminal_term(dense, code, docked, rw):
    """The terminal reward (n,): on a failure (``code`` != 0, not docked) (min(r, 0) - r_max)
    / (1 - gamma), which never pays; on docking dock_bonus r_max / (1 - gamma)."""
    scale = 1.0 / (1.0 - rw.terminal_gamma)
    fail = (np.minimum(dense, 0.0) - rw.max_reward) * scale
    return np.where(docked, rw.dock_bonus * rw.max_reward * scale,
                    np.where(code != 0, fail, 0.0))


def observe(ps: PortState, gd: Guidance, g: Geometry, ob, steps, limit) -> np.ndarray:
    """The observations (n, OBS_DIM) float32 of the port states at ``steps`` (n,) steps of the
    time limit ``limit`` (``ob`` the observation section)."""
    R = ps.R_r
    clip = ob.clip
    v = ps.dvel + (1.0 - gd.sigma)[:, None] * cross(ps.w_bl, ps.delta)
    d_f, v_f, e_f = mtv(R, ps.delta), mtv(R, v), mtv(R, gd.e_v)
    cols = [
        np.clip(d_f / ob.position_scale, -clip, clip),
        np.clip(v_f / ob.velocity_scale, -clip, clip),
        np.clip(e_f / ob.velocity_scale, -clip, clip),
        np.tanh(d_f / ob.fine_position), np.tanh(e_f / ob.fine_velocity), ps.q_e,
        np.clip(ps.w_r / ob.rate_scale, -clip, clip),
        np.clip(gd.e_w / ob.rate_scale, -clip, clip),
        np.tanh(ps.phi / ob.fine_angle), np.tanh(gd.e_w / ob.fine_rate),
        mtv(R, g.a_t),
        np.clip(mtv(R, ps.w_bl) / ob.rate_scale, -clip, clip),
        np.stack([np.clip(ps.s / ob.position_scale, -2.0, 2.0),
                  np.clip(ps.lateral / ob.position_scale, -2.0, 2.0),
                  np.minimum(gd.ratio, 2.0), gd.sigma,
                  np.clip(ps.closing / speed_limit(ps.range, g), -2.0, 2.0)], -1),
        ((limit - steps) / limit)[:, None],
    ]
    return np.concatenate(cols, -1).astype(np.float32)
