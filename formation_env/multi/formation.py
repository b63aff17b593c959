"""Several followers of one leader as rows of one core batch: geometries, start states, and the
per-agent observation, reward and collision terms (numpy only; no PettingZoo).

Every follower is one row of a :mod:`formation_env.core` batch. All rows start with the same
leader state (the leader columns 0:13 of row 0) and share the physics parameters; since the
leader's motion does not depend on the follower, the leader columns of all rows stay equal bit
for bit (tests/multi). The core gives each row its own observation, reward terms, termination
and success; this module adds what couples the followers (distances in metres, LVLH axes):

* the observation of follower i: its core observation row, then for each of its k nearest
  neighbours j (nearest first) ``clip((p_j - p_i) / neighbour_scale)`` and
  ``clip((v_j - v_i) / observation.velocity_scale)`` (6 features per neighbour, clipped to
  +-``observation.clip``);
* the separation term of follower i's reward,
  ``-separation_weight * sum_j max(0, 1 - d_ij / separation_radius)``;
* optionally, an avoidance field in the guidance of follower i's velocity term: the single
  env prices ``|v - v_c|`` against its guidance command v_c (straight at the target); with
  ``avoidance_speed`` > 0 the command becomes ``v_c + v_a``, v_a a roundabout about the LVLH
  radial axis (:func:`avoidance_velocity`), and the command's extra part v_a is observed;
* a collision: two followers within ``collision_radius`` (2 m). It ends the episode.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from formation_env import core, validation
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_mul, rotvec_to_quat
from formation_env.dynamics.state import co_moving_velocity
from formation_env.task.guidance import guidance_gains
from formation_env.task.terminal import terminal_penalties

#: The leader's columns of a state row (r_l, v_l, q_il, w_l).
LEADER = slice(L.R_L.start, L.W_L.stop)
#: Centre of the preset formations [m], LVLH (x radial, y along-track, z cross-track).
CENTRE = (0.0, 50.0, 0.0)
#: Circumradius of the preset formations [m].
RADIUS = 20.0
#: The along-track line the "triangle" and "tetrahedron" presets start from: followers
#: LINE_SPACING [m] apart, the first LINE_SPACING behind the leader, LINE_OFFSET [m]
#: cross-track (so that no straight path to the formation passes near the leader).
LINE_SPACING = 15.0
LINE_OFFSET = -30.0
#: Features per neighbour: relative position (3) and relative velocity (3).
NEIGHBOUR_FEATURES = 6


@dataclass(frozen=True, eq=False)
class Geometry:
    """A reconfiguration of n followers: start and target poses relative to the leader.

    Attributes:
        name: a label.
        start, target: (n, 3) positions p [m], LVLH.
        start_q, target_q: (n, 4) attitudes q_r (follower body relative to leader body, unit,
            scalar first).
    """

    name: str
    start: np.ndarray
    start_q: np.ndarray
    target: np.ndarray
    target_q: np.ndarray

    @property
    def n(self) -> int:
        return self.start.shape[0]


def _about_x(angles) -> np.ndarray:
    """(n, 4) rotations by ``angles`` (n,) [rad] about the x axis."""
    angles = np.asarray(angles, dtype=float)
    return rotvec_to_quat(np.stack([angles, 0 * angles, 0 * angles], -1))


def _polygon(n: int, phase: float = 0.0):
    """Vertices (n, 3) of a regular n-gon of circumradius RADIUS about CENTRE in the
    along-track / cross-track plane, and their polar angles (n,) [rad]."""
    theta = phase + 2.0 * math.pi * np.arange(n) / n
    v = np.stack([0 * theta, np.cos(theta), np.sin(theta)], -1) * RADIUS + CENTRE
    return v, theta


def _line(n: int) -> np.ndarray:
    """n positions on the along-track line behind the leader (LINE_SPACING, LINE_OFFSET)."""
    return np.stack([np.zeros(n), -LINE_SPACING * (1.0 + np.arange(n)),
                     np.full(n, LINE_OFFSET)], -1)


def triangle(n: int = 3) -> Geometry:
    """From a line behind the leader to a regular n-gon (a triangle for n = 3), follower i
    turned by its vertex's polar angle about x."""
    v, theta = _polygon(n)
    return Geometry("triangle", _line(n), _about_x(np.zeros(n)), v, _about_x(theta))


def tetrahedron(n: int = 4) -> Geometry:
    """From a line behind the leader to a regular tetrahedron of circumradius RADIUS about
    CENTRE, follower i turned by 90 deg about its vertex's direction. n must be 4."""
    if n != 4:
        raise ValueError(f"n_followers must be 4 for formation 'tetrahedron', got {n}")
    d = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / math.sqrt(3.0)
    return Geometry("tetrahedron", _line(n), _about_x(np.zeros(n)), CENTRE + RADIUS * d,
                    rotvec_to_quat(d * (math.pi / 2)))


def crossing(n: int = 3) -> Geometry:
    """A regular n-gon whose followers each fly to the point opposite their vertex through
    the centre: every straight path crosses at CENTRE, all at the same time for identical
    uncoordinated controllers. Attitudes: turned by the start / target polar angle about x."""
    v, theta = _polygon(n, math.pi / 2)
    opposite = 2.0 * np.asarray(CENTRE) - v
    return Geometry("crossing", v, _about_x(theta), opposite, _about_x(theta + math.pi))


#: The preset geometries, by name: ``f(n) -> Geometry``.
FORMATIONS = {"triangle": triangle, "tetrahedron": tetrahedron, "crossing": crossing}
#: Followers of a preset when ``n_followers`` is not given.
DEFAULT_FOLLOWERS = {"triangle": 3, "tetrahedron": 4, "crossing": 3}


def _array(value, name: str, n: int | None, width: int) -> np.ndarray:
    a = np.array(validation.real_array(value, name, f"(n, {width})"), dtype=np.float64, ndmin=2)
    if a.ndim != 2 or a.shape[1] != width or (n is not None and a.shape[0] != n):
        want = f"({'n' if n is None else n}, {width})"
        raise ValueError(f"{name} must have shape {want}, got {np.shape(value)}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite, got {validation.short(value)}")
    return a


def _unit_quaternions(q: np.ndarray, name: str) -> np.ndarray:
    bad = np.abs(np.linalg.norm(q, axis=1) - 1.0) > core.QUAT_TOL
    if bad.any():
        raise ValueError(f"{name} must hold unit quaternions, scalar first (| |q| - 1 | <= "
                         f"{core.QUAT_TOL:g}), got rows {np.flatnonzero(bad).tolist()}")
    return q


_GEOMETRY_KEYS = ("start", "target", "start_attitude", "target_attitude")


def _from_mapping(spec: Mapping, n: int | None) -> Geometry:
    unknown = [k for k in spec if k not in _GEOMETRY_KEYS]
    missing = [k for k in ("start", "target") if k not in spec]
    if unknown or missing:
        raise ValueError(f"formation mapping: keys {list(_GEOMETRY_KEYS)} (start and target "
                         f"required); unknown {unknown}, missing {missing}")
    start = _array(spec["start"], "formation['start']", n, 3)
    n = start.shape[0]
    target = _array(spec["target"], "formation['target']", n, 3)
    ident = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    qs = [_unit_quaternions(_array(spec[k], f"formation[{k!r}]", n, 4), f"formation[{k!r}]")
          if k in spec else ident for k in ("start_attitude", "target_attitude")]
    return Geometry("custom", start, qs[0], target, qs[1])


def make_geometry(formation, n_followers=None) -> Geometry:
    """A :class:`Geometry` from a preset name (:data:`FORMATIONS`; ``n_followers`` defaults to
    :data:`DEFAULT_FOLLOWERS`), a mapping ``{"start": (n, 3), "target": (n, 3)[,
    "start_attitude": (n, 4), "target_attitude": (n, 4)]}`` (identity attitudes by default), or
    a Geometry; ValueError / TypeError naming what is wrong."""
    n = core.check_count(n_followers, "n_followers", optional=True)
    if isinstance(formation, Geometry):
        geom = formation
    elif isinstance(formation, str):
        if formation not in FORMATIONS:
            raise ValueError(f"formation must be one of {list(FORMATIONS)} or a mapping, "
                             f"got {formation!r}")
        geom = FORMATIONS[formation](n or DEFAULT_FOLLOWERS[formation])
    elif isinstance(formation, Mapping):
        geom = _from_mapping(formation, n)
    else:
        raise TypeError(f"formation must be a name in {list(FORMATIONS)}, a mapping or a "
                        f"Geometry, got {type(formation).__name__} {validation.short(formation)}")
    if n is not None and geom.n != n:
        raise ValueError(f"n_followers = {n} but the formation has {geom.n} followers")
    return geom


def check_separated(p: np.ndarray, radius: float, name: str, what: str = "collision radius"):
    """ValueError when two of the positions p (n, 3) [m] lie within ``radius`` [m] (the
    ``what``)."""
    d = pair_distances(p[None])[0]
    if (d <= radius).any():
        i, j = np.argwhere(d <= radius)[0]
        raise ValueError(f"{name}: followers {i} and {j} are {d[i, j]:.3g} m apart, within the "
                         f"{what} {radius:g} m")


# --- start states ---------------------------------------------------------------------------------
def start_state(rng: np.random.Generator, params: core.Params, geom: Geometry) -> core.State:
    """The n followers' start (n rows): ``core.initial(rng, params, n)`` (the configured start
    noise of each row), moved to the geometry's start poses (the noise kept as an offset:
    position and velocity added, attitude composed in the body) and given row 0's leader."""
    n = geom.n
    st = core.initial(rng, params, n)
    model = params.model
    x = st.x.copy()
    dp = x[:, L.P] - np.asarray(params.config.task.start_position)
    dv = x[:, L.V] - co_moving_velocity(st.x, model)
    x[:, LEADER] = x[0, LEADER]
    x[:, L.P] = geom.start + dp
    x[:, L.V] = co_moving_velocity(x, model) + dv
    x[:, L.Q_R] = quat_mul(geom.start_q, st.x[:, L.Q_R])
    return core.from_physical(x, params, np.concatenate([geom.target, geom.target_q], 1))


# --- coupling terms, batch-first over m formations of n followers --------------------------------
def pair_distances(p: np.ndarray) -> np.ndarray:
    """(m, n, n) distances [m] between the followers at positions p (m, n, 3); inf on the
    diagonal."""
    d = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    d[:, np.arange(p.shape[1]), np.arange(p.shape[1])] = np.inf
    return d


def neighbour_features(x: np.ndarray, d: np.ndarray, k: int, position_scale: float,
                       velocity_scale: float, clip: float) -> np.ndarray:
    """(m, n, 6 k) float32: for each follower its k nearest neighbours (nearest first, ties by
    index), relative position / position_scale and relative velocity / velocity_scale, clipped
    to +-clip. x (m, n, 26) the states, d (m, n, n) from :func:`pair_distances`."""
    m, n = d.shape[:2]
    order = np.argsort(d, axis=-1, kind="stable")[:, :, :k]  # (m, n, k)
    rows = np.arange(m)[:, None, None]
    p, v = x[..., L.P], x[..., L.V]
    dp = (p[rows, order] - p[:, :, None, :]) / position_scale
    dv = (v[rows, order] - v[:, :, None, :]) / velocity_scale
    f = np.clip(np.concatenate([dp, dv], -1), -clip, clip)
    return f.reshape(m, n, k * NEIGHBOUR_FEATURES).astype(np.float32)


def separation_term(d: np.ndarray, radius: float, weight: float) -> np.ndarray:
    """(m, n) the separation reward term: ``-weight * sum_j max(0, 1 - d_ij / radius)``."""
    return -weight * np.maximum(0.0, 1.0 - d / radius).sum(-1)


#: The axis of the avoidance roundabout (LVLH radial).
ROUNDABOUT_AXIS = np.array([1.0, 0.0, 0.0])


def avoidance_velocity(p: np.ndarray, d: np.ndarray, radius: float, speed: float) -> np.ndarray:
    """(m, n, 3) [m/s] the avoidance part of the guidance command of each follower:
    ``v_a,i = speed * sum_j max(0, 1 - d_ij / radius) (u_ij + x_hat x u_ij)``, u_ij the unit
    vector from follower j to i. The first part pushes apart; the second turns the same
    magnitude by 90 deg about the radial axis x_hat, so that followers meeting head on pass
    each other on the same side (a roundabout: a field of repulsion alone stops a symmetric
    crossing at a standstill). p (m, n, 3) positions [m], d (m, n, n) from
    :func:`pair_distances`."""
    rel = p[:, :, None, :] - p[:, None, :, :]  # (m, n, n, 3): p_i - p_j
    w = np.maximum(0.0, 1.0 - d / radius)  # 0 on the diagonal (d = inf) and beyond radius
    u = rel / np.where(np.isfinite(d), d, 1.0)[..., None]
    push = u + np.cross(ROUNDABOUT_AXIS, u)
    return speed * np.einsum("mij,mijk->mik", w, push)


def guidance_error(x: np.ndarray, target_p: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """(rows, 3) v - v_c, the single env's velocity guidance error (v_c = -sat(k_p e_p,
    v_max)), from the states x (rows, 26) and target positions (rows, 3): the core's
    (:func:`formation_env.task.guidance.guidance_gain`)."""
    e = x[:, L.P] - target_p
    d = np.sqrt((e * e).sum(-1))
    gain = guidance_gains(coef[core.K.K_P], coef[core.K.V_MAX], d)
    return x[:, L.V] + gain[:, None] * e


def terminal_penalty(r: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """The core's termination reward for per-step rewards r: ``(min(r, 0) - r_max) / (1 -
    gamma)`` (:func:`formation_env.task.terminal.terminal_penalty`; ending never pays)."""
    return terminal_penalties(r, coef[core.K.R_MAX], coef[core.K.GAMMA])
