"""Start states of the functional core: the random draws of a reset and the states they give.

* :func:`initial` ``(rng, params, n)`` -- n start states (and targets) drawn from one generator;
  :func:`initial_from` ``(rngs, params)`` -- one per generator;
* :func:`from_physical` -- a :class:`State` of given physical states (checked);
* :func:`leader_orbit_states` -- the leader's ECI position and velocity on the configured orbit.

The random numbers of one env are drawn in a fixed order (:data:`DRAWS`), env after env; the
physics of all rows is then computed at once with row-independent operations, so a row does not
depend on the batch it was drawn in. Units are SI; angles in the config are degrees.
"""

from __future__ import annotations

import math

import numpy as np

from formation_env.config import EnvConfig
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import dcm_to_quat, lvlh_basis, quat_mul, rotvec_to_quat
from formation_env.dynamics.model import leader_kinematics
from formation_env.dynamics.state import co_moving_velocity
from formation_env.params import Params, State, make_params
from formation_env.validation import check_state, check_target

# --- the random numbers of one env's start (see initial) -----------------------------------------
DRAWS = L.Layout("Random numbers of one start, in draw order:")
D_NU = DRAWS.add("nu", 1, "U(true_anomaly_deg)", "start true anomaly [deg]")
D_POS = DRAWS.add("position", 3, "U(-1, 1)", "start position noise")
D_VEL = DRAWS.add("velocity", 3, "U(-1, 1)", "start velocity noise")
D_ATT = DRAWS.add("attitude", 3, "U(-1, 1)", "start attitude noise")
D_RATE = DRAWS.add("rate", 3, "U(-1, 1)", "start rate noise")
D_TARGET_P = DRAWS.add("target_position", 3, "U(-1, 1)", "random target position")
D_TARGET_AXIS = DRAWS.add("target_axis", 3, "N(0, 1)", "random target rotation axis")
D_TARGET_ANGLE = DRAWS.add("target_angle", 1, "U(0, 1)", "random target angle (fraction)")
D_SHELL_DIRECTION = DRAWS.add("shell_direction", 3, "N(0, 1)",
                              "shell target: direction of the position")
D_SHELL_RADIUS = DRAWS.add("shell_radius", 1, "U(0, 1)",
                           "shell target: radius (fraction of the shell's volume)")
D_SHELL_QUATERNION = DRAWS.add("shell_quaternion", 4, "N(0, 1)",
                               "shell target: attitude (normalised: uniform on SO(3))")
DRAW_SIZE = DRAWS.size

_DEG = math.pi / 180.0


def _draw(rng, cfg: EnvConfig):
    """One env's random numbers, in a fixed order (see :func:`initial`): a (DRAW_SIZE,) row
    laid out as :data:`DRAWS`."""
    orbit, task = cfg.scenario.orbit, cfg.task
    row = np.zeros(DRAW_SIZE)
    row[D_NU] = rng.uniform(orbit.true_anomaly_deg[0], orbit.true_anomaly_deg[1])
    row[D_POS.start:D_RATE.stop] = rng.uniform(-1.0, 1.0, 12)  # the four noises at once
    if task.randomize_target and task.target_distribution == "shell":
        row[D_SHELL_DIRECTION] = rng.normal(size=3)
        row[D_SHELL_RADIUS] = rng.uniform(0.0, 1.0)
        row[D_SHELL_QUATERNION] = rng.normal(size=4)
    elif task.randomize_target:
        row[D_TARGET_P] = rng.uniform(-1.0, 1.0, 3)
        row[D_TARGET_AXIS] = rng.normal(size=3)
        row[D_TARGET_ANGLE] = rng.uniform(0.0, 1.0)
    return row


def leader_orbit_states(params: Params, nu):
    """The leader's ECI position [m] and velocity [m/s], (k, 3) each, at true anomalies nu (k,)
    [rad] on the configured orbit (docs/model.md), written out elementwise so that every row is
    independent of the batch size (:func:`formation_env.dynamics.orbit.elements_to_eci` is the
    same orbit for one anomaly, through 3x3 rotation products: not the same bits)."""
    orbit = params.config.scenario.orbit
    mu = params.model[L.MU]
    e, a = orbit.eccentricity, orbit.semi_major_axis
    l = a * (1.0 - e * e)
    h = math.sqrt(mu * l)
    cO, sO = math.cos(orbit.raan_deg * _DEG), math.sin(orbit.raan_deg * _DEG)
    ci, si = math.cos(orbit.inclination_deg * _DEG), math.sin(orbit.inclination_deg * _DEG)
    u = orbit.argp_deg * _DEG + nu
    cu, su = np.cos(u), np.sin(u)
    e_r = np.stack([cO * cu - sO * su * ci, sO * cu + cO * su * ci, su * si], -1)
    e_t = np.stack([-cO * su - sO * cu * ci, -sO * su + cO * cu * ci, cu * si], -1)
    k = 1.0 + e * np.cos(nu)
    r = (l / k)[:, None] * e_r
    v = (mu / h) * ((e * np.sin(nu))[:, None] * e_r + k[:, None] * e_t)
    return r, v


def initial(rng: np.random.Generator, params: Params | EnvConfig, n: int = 1) -> State:
    """Draw ``n`` start states from ``rng``, one env after another.

    Per env, in this order: the true anomaly (uniform in ``orbit.true_anomaly_deg``), twelve
    uniforms in [-1, 1] (position, velocity, attitude and rate noise), and -- with a randomised
    target -- three uniforms (target position), three normals (rotation axis) and one uniform
    (rotation angle); with ``task.target_distribution = "shell"`` instead three normals
    (direction), one uniform (radius) and four normals (attitude). See :func:`initial_from`
    for one generator per env.
    """
    return initial_from([rng] * n, params)


def initial_from(rngs, params: Params | EnvConfig) -> State:
    """One start state per generator in ``rngs`` (env i drawn from ``rngs[i]``).

    The random numbers are drawn env by env; the physics is then computed for all rows at once
    with row-independent operations, so each row equals ``initial(rngs[i], params, 1)``.
    """
    if isinstance(params, EnvConfig):
        params = make_params(params)
    n = len(rngs)
    D = np.array([_draw(g, params.config) for g in rngs]).reshape(n, DRAW_SIZE)
    return State(_start_states(D, params), _targets(D, params.config.task),
                 np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=np.int64))


def _start_states(D, params: Params):
    """The physical start states (n, 26) of the draws D (n, DRAW_SIZE): the leader on its orbit
    (its body aligned with LVLH), the follower at the noisy start pose with the co-moving
    velocity plus noise."""
    task, sc = params.config.task, params.config.scenario
    n = D.shape[0]
    x = np.zeros((n, L.STATE_SIZE))
    r, v = leader_orbit_states(params, D[:, D_NU] * _DEG)
    x[:, L.R_L], x[:, L.V_L] = r, v
    x[:, L.P] = np.asarray(task.start_position) + D[:, D_POS] * task.start_position_noise
    x[:, L.Q_L] = (1.0, 0.0, 0.0, 0.0)
    x[:, L.Q_R] = rotvec_to_quat(D[:, D_ATT] * (task.start_attitude_noise_deg * _DEG))
    x[:, L.W_R] = D[:, D_RATE] * (task.start_rate_noise_deg * _DEG)
    model = np.broadcast_to(params.model[-1] if params.model.ndim == 2 else params.model,
                            (n, L.PARAM_SIZE))
    x[:, L.V] = co_moving_velocity(x, model) + D[:, D_VEL] * task.start_velocity_noise
    if sc.leader_attitude != "lvlh":
        # the leader body starts aligned with LVLH (turning with it when rigid)
        x[:, L.Q_L] = dcm_to_quat(lvlh_basis(r, v))
        if sc.leader_attitude == "rigid":
            x[:, L.W_L] = leader_kinematics(x, model)["w"]
    return x


def _targets(D, task):
    """The targets (n, 7) [p_d, q_d] of the draws D (n, DRAW_SIZE): the configured one, or a
    random one around it (``randomize_target``), or uniform in a shell."""
    n = D.shape[0]
    target = np.zeros((n, 7))
    target[:, :3] = task.target_position
    target[:, 3:] = task.target_quaternion
    if task.randomize_target and task.target_distribution == "shell":
        # uniform in the shell's volume: r^3 uniform between the radii cubed; uniform on SO(3):
        # a normalised 4-D normal vector (Shoemake); q and -q are the same attitude
        r_in, r_out = task.target_radius_range
        direction = D[:, D_SHELL_DIRECTION]
        direction = direction / np.maximum(np.linalg.norm(direction, axis=1), 1e-300)[:, None]
        radius = np.cbrt(r_in ** 3 + D[:, D_SHELL_RADIUS] * (r_out ** 3 - r_in ** 3))
        target[:, :3] = direction * radius[:, None]
        quat = D[:, D_SHELL_QUATERNION]
        target[:, 3:] = quat / np.maximum(np.linalg.norm(quat, axis=1), 1e-300)[:, None]
    elif task.randomize_target:
        target[:, :3] += D[:, D_TARGET_P] * task.target_position_range
        axis = D[:, D_TARGET_AXIS]
        axis = axis / np.maximum(np.linalg.norm(axis, axis=1), 1e-300)[:, None]
        angle = D[:, D_TARGET_ANGLE] * (task.target_attitude_range_deg * _DEG)
        dq = rotvec_to_quat(axis * angle[:, None])
        target[:, 3:] = quat_mul(np.asarray(task.target_quaternion), dq)
    return target


def from_physical(x, params: Params, target=None) -> State:
    """A :class:`State` from given physical states x (n, 26) (and targets (n, 7)); ValueError
    (from :func:`check_state`, :func:`check_target`) for a state or target that is not one."""
    x = check_state(x, params, "state")
    n = x.shape[0]
    if target is None:
        t = params.config.task
        target = np.broadcast_to(np.r_[t.target_position, t.target_quaternion], (n, 7))
    target = check_target(target, n, "target")
    return State(x, np.ascontiguousarray(target), np.zeros(n, dtype=np.int64), np.zeros(n),
                 np.zeros(n, dtype=np.int64))
