"""The functional core of the Formation6DOF environment: pure, batch-first, no Gymnasium.

Both adapters (:mod:`formation_env.envs.formation` at batch size 1, :mod:`formation_env.envs.vector`
and :mod:`formation_env.envs.sb3` at batch size n) are thin layers over four functions:

* :func:`initial` ``(rng, params, n) -> State`` -- draw n start states (and targets);
* :func:`step` ``(state, action, params) -> Step`` -- one control step of every env: clip and
  scale the action, RK4 with zero-order hold (the physics kernel), then observation, reward and
  its terms, termination and success, all in one compiled call (:func:`advance`, on all
  threads for large batches); :func:`step_into` is the same step into reusable
  :class:`StepBuffers` (the hot path of every adapter, which copies out what it hands out);
* :func:`observation`, :func:`reward` ``-> (reward, terms)``, :func:`terminal` -- the same pass
  exposed piecewise, for analysis and tests.

Nothing is mutated: every call returns new arrays (except :func:`step_into`, which writes the
buffers it is given). The time limit and auto-reset belong to the adapters; the state counts the
steps since the reset (``State.t``, read by the time-to-go features and the fixed arrival time
of the reward). Units are SI except where a name says ``_deg``.

State (:class:`State`), batch n:
    x (n, 26) the physical state (:mod:`formation_env.dynamics.layout`); target (n, 7) p_d [m]
    (LVLH) and q_d (follower body relative to leader body, scalar first); held (n,) int64 the
    consecutive steps inside the success tolerances; delta_v (n,) [m/s] used so far; t (n,)
    int64 the steps since the reset (None reads as 0: the episode clock the time-to-go features
    and the fixed arrival time of the reward read; the adapters' time limit stays theirs).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from formation_env.config import EnvConfig
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import dcm_to_quat, lvlh_basis, quat_mul, rotvec_to_quat
from formation_env.dynamics.model import leader_kinematics
from formation_env.dynamics.orbit import orbital_phase
from formation_env.dynamics.state import co_moving_velocity
from formation_env.task.guidance import guidance_error
from formation_env.task.hold import arrival_steps, hold_steps
from formation_env.task.terminal import terminal_penalty
from formation_env.validation import (  # noqa: F401 (re-exported)
    FIELD_OF,
    MAX_POSITION,
    MAX_RATE,
    MAX_SPEED,
    QUAT_TOL,
    STATE_FIELDS,
    check_action,
    check_bool,
    check_count,
    check_options,
    check_seed,
    check_state,
    check_target,
    first,
    is_int,
    nonfinite_action_message,
    norms,
    real_array,
    short,
)

# --- reward terms, in the order of ``Step.terms`` (info keys are "reward_" + name) ---------------
TERM_NAMES = (
    "position",
    "attitude",
    "velocity",
    "rate",
    "position_fine",
    "attitude_fine",
    "ctrl",
    "terminal",
)
N_TERMS = len(TERM_NAMES)

# --- termination reasons (bit flags in Step.reason) ---------------------------------------------
COLLISION, ESCAPE, TUMBLING, NONFINITE = 1, 2, 4, 8
REASONS = {COLLISION: "collision", ESCAPE: "escape", TUMBLING: "tumbling", NONFINITE: "nonfinite"}

# --- observation features (the compiled pass writes o[<offset> + k]) -----------------------------
OBSERVATION = L.Layout("Observation (obs_dim,), float32:")
O_E_P = OBSERVATION.add("e_p", 3, "e_p / position_scale", "position error p - p_d, LVLH")
O_V = OBSERVATION.add("v", 3, "v / velocity_scale", "relative velocity p_dot")
O_Q_E = OBSERVATION.add("q_e", 4, "unit", "error quaternion conj(q_d) (x) q_r, eta >= 0")
O_W_R = OBSERVATION.add("w_r", 3, "w_r / rate_scale", "relative angular velocity")
O_PHASE = OBSERVATION.add("phase", 2, "unit", "orbital phase cos nu, sin nu")
O_E_P_FINE = OBSERVATION.add("e_p_fine", 3, "tanh(e_p / fine_position)", "fine position")
O_V_FINE = OBSERVATION.add("v_fine", 3, "tanh(v / fine_velocity)", "fine velocity")
O_PHI_FINE = OBSERVATION.add("phi_fine", 3, "tanh(phi / fine_angle)", "fine attitude")
O_W_R_FINE = OBSERVATION.add("w_r_fine", 3, "tanh(w_r / fine_rate)", "fine rate")
O_TARGET_P = OBSERVATION.add("target_p", 3, "p_d / target_scale",
                             "target position (randomised target only)")
O_TARGET_Q = OBSERVATION.add("target_q", 4, "unit", "target attitude q_d, eta >= 0 "
                             "(randomised target only)")
O_V_GUIDE = OBSERVATION.add("v_guide", 3, "(v - v_c) / velocity_scale",
                            "velocity guidance error (guidance features only)")
O_W_GUIDE = OBSERVATION.add("w_guide", 3, "(w_r - w_c) / rate_scale",
                            "rate guidance error (guidance features only)")
O_V_GUIDE_FINE = OBSERVATION.add("v_guide_fine", 3, "tanh((v - v_c) / fine_velocity)",
                                 "fine velocity guidance error (guidance features only)")
O_W_GUIDE_FINE = OBSERVATION.add("w_guide_fine", 3, "tanh((w_r - w_c) / fine_rate)",
                                 "fine rate guidance error (guidance features only)")
O_TIME = OBSERVATION.add("time_to_go", 2, "(T - t) / T, (t_a - t) / T",
                         "time to go to the time limit T and to the arrival t_a (time-to-go "
                         "features only)")
#: Features bounded by ``observation.clip`` (the others lie in [-1, 1]).
CLIPPED_FEATURES = ("e_p", "v", "w_r", "target_p", "v_guide", "w_guide")
#: Length without the optional features; the extra length of each optional group (a group
#: absent from an env's observation shifts the groups after it forward).
OBS_BASE = O_TARGET_P.start
OBS_TARGET = O_V_GUIDE.start - OBS_BASE
OBS_GUIDANCE = O_TIME.start - O_V_GUIDE.start
OBS_TIME = OBSERVATION.size - O_TIME.start

# --- per-step record (Step.record columns) --------------------------------------------------------
RECORD = L.Layout("Per-step record (RECORD_SIZE,), float64:")
R_REWARD = RECORD.add("reward", 1, "r", "reward, the sum of the terms")
R_TERMS = RECORD.add("terms", N_TERMS, "", "reward terms, in the order of TERM_NAMES")
R_POS_ERR = RECORD.add("position_error", 1, "|e_p|", "position error [m]")
R_VEL_ERR = RECORD.add("velocity_error", 1, "|v|", "speed [m/s]")
R_ATT_ERR = RECORD.add("attitude_error", 1, "theta", "attitude error [deg]")
R_RATE_ERR = RECORD.add("rate_error", 1, "|w_r|", "rate [deg/s]")
R_DIST_LEADER = RECORD.add("distance_to_leader", 1, "|p|", "distance to the leader [m]")
R_TERMS0 = R_TERMS.start
RECORD_SIZE = RECORD.size

# --- task constants: the packed coefficient vector read by the compiled pass (K.<NAME>) ---------
_DEG = math.pi / 180.0


def _hold_steps(cfg):
    """:func:`formation_env.task.hold.hold_steps` of the task."""
    return hold_steps(cfg.task.success_hold_time, cfg.scenario.dt)


def _arrival_steps(cfg):
    """The first step count t with t dt >= task.arrival_time
    (:func:`formation_env.task.hold.arrival_steps`)."""
    return arrival_steps(cfg.task.arrival_time, cfg.scenario.dt)


#: (name, value from an EnvConfig, meaning [unit]), in the order of the packed vector.
COEFFICIENTS = (
    ("MU", lambda c: c.scenario.model_params().mu, "gravitational parameter [m^3/s^2]"),
    ("M_F", lambda c: c.scenario.follower.mass, "follower mass [kg]"),
    ("DT", lambda c: c.scenario.dt, "control step [s]"),
    ("F_SCALE", lambda c: c.scenario.actuators.max_force, "force limit [N]"),
    ("T_SCALE", lambda c: c.scenario.actuators.max_torque, "torque limit [N m]"),
    ("K_P", lambda c: c.reward.guidance_position_gain, "guidance gain [1/s]"),
    ("V_MAX", lambda c: c.reward.guidance_max_speed, "guidance speed limit [m/s]"),
    ("K_Q", lambda c: c.reward.guidance_attitude_gain, "guidance gain [1/s]"),
    ("W_MAX", lambda c: c.reward.guidance_max_rate, "guidance rate limit [rad/s]"),
    ("W_POS", lambda c: c.reward.position_weight, "position weight"),
    ("S_POS", lambda c: c.reward.position_scale, "position scale [m]"),
    ("W_ATT", lambda c: c.reward.attitude_weight, "attitude weight"),
    ("W_VEL", lambda c: c.reward.velocity_weight, "velocity weight"),
    ("S_VEL", lambda c: c.reward.velocity_scale, "velocity scale [m/s]"),
    ("W_RATE", lambda c: c.reward.rate_weight, "rate weight"),
    ("S_RATE", lambda c: c.reward.rate_scale, "rate scale [rad/s]"),
    ("KP1", lambda c: c.reward.position_kernel_weights[0], "position kernel 1 weight"),
    ("SP1", lambda c: c.reward.position_kernel_scales[0], "position kernel 1 scale [m]"),
    ("KP2", lambda c: c.reward.position_kernel_weights[1], "position kernel 2 weight"),
    ("SP2", lambda c: c.reward.position_kernel_scales[1], "position kernel 2 scale [m]"),
    ("KA1", lambda c: c.reward.attitude_kernel_weights[0], "attitude kernel 1 weight"),
    ("SA1", lambda c: c.reward.attitude_kernel_scales_deg[0] * _DEG,
     "attitude kernel 1 scale [rad]"),
    ("KA2", lambda c: c.reward.attitude_kernel_weights[1], "attitude kernel 2 weight"),
    ("SA2", lambda c: c.reward.attitude_kernel_scales_deg[1] * _DEG,
     "attitude kernel 2 scale [rad]"),
    ("W_FORCE", lambda c: c.reward.force_weight, "force effort weight"),
    ("W_TORQUE", lambda c: c.reward.torque_weight, "torque effort weight"),
    ("R_MAX", lambda c: c.reward.max_reward, "largest per-step reward"),
    ("GAMMA", lambda c: c.reward.terminal_gamma, "terminal gamma"),
    ("KEEP_OUT", lambda c: c.task.keep_out_radius, "collision radius [m]"),
    ("ESCAPE", lambda c: c.task.escape_radius, "escape radius [m]"),
    ("MAX_RATE", lambda c: c.task.max_rate, "tumbling limit [rad/s]"),
    ("TOL_P", lambda c: c.task.success_position, "success tolerance [m]"),
    ("TOL_V", lambda c: c.task.success_velocity, "success tolerance [m/s]"),
    ("TOL_A", lambda c: c.task.success_attitude_deg * _DEG, "success tolerance [rad]"),
    ("TOL_W", lambda c: c.task.success_rate_deg * _DEG, "success tolerance [rad/s]"),
    ("HOLD_STEPS", _hold_steps, "steps the tolerances must hold"),
    ("O_POS", lambda c: c.observation.position_scale, "observation scale [m]"),
    ("O_VEL", lambda c: c.observation.velocity_scale, "observation scale [m/s]"),
    ("O_RATE", lambda c: c.observation.rate_scale, "observation scale [rad/s]"),
    ("F_POS", lambda c: c.observation.fine_position, "fine scale [m]"),
    ("F_VEL", lambda c: c.observation.fine_velocity, "fine scale [m/s]"),
    ("F_ANG", lambda c: c.observation.fine_angle, "fine scale [rad]"),
    ("F_RATE", lambda c: c.observation.fine_rate, "fine scale [rad/s]"),
    ("O_TARGET", lambda c: c.observation.target_scale, "target observation scale [m]"),
    ("O_CLIP", lambda c: c.observation.clip, "bound of the coarse features"),
    ("RANDOMIZE", lambda c: float(c.task.randomize_target), "1.0 with a randomised target"),
    ("GUIDANCE_OBS", lambda c: float(c.observation.guidance_features),
     "1.0: the guidance errors are observed"),
    ("FUEL_W", lambda c: c.reward.fuel_weight, "delta-v weight [1/(m/s)]"),
    ("HOLD_BONUS", lambda c: c.reward.hold_bonus, "reward per step inside the tolerances"),
    ("PROGRESS", lambda c: c.reward.progress_weight, "progress weight [1/m]"),
    ("ARRIVAL", _arrival_steps, "steps before the position terms count"),
    ("T_LIMIT", lambda c: c.task.max_episode_steps, "time limit [steps]"),
    ("TIME_OBS", lambda c: float(c.observation.time_to_go), "1.0: the time to go is observed"),
)
K = IntEnum("K", [name for name, _, _ in COEFFICIENTS], start=0)
#: The optional observation groups: (first offset, end offset, the coefficient that is nonzero
#: when the group is present), in the order of :data:`OBSERVATION`.
OPTIONAL_GROUPS = ((OBS_BASE, O_V_GUIDE.start, K.RANDOMIZE),
                   (O_V_GUIDE.start, O_TIME.start, K.GUIDANCE_OBS),
                   (O_TIME.start, OBSERVATION.size, K.TIME_OBS))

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


class Params(NamedTuple):
    """Everything :func:`step` needs, derived once from an :class:`EnvConfig`.

    Attributes:
        config: the source configuration.
        model: (PARAM_SIZE,) packed physics parameters (:meth:`ModelParams.pack`).
        coef: packed task, reward and observation constants.
        action_scale: (6,) the actuator limits [N, N, N, N m, N m, N m] (action 1 maps to them).
        action_exponent: k of the action map ``u = action_scale * sign(a) |a|^k``.
        dt: control step [s]; substeps: RK4 substeps per step.
        obs_dim: observation length (27, plus each optional group present:
            :data:`OPTIONAL_GROUPS`).
    """

    config: EnvConfig
    model: np.ndarray
    coef: np.ndarray
    action_scale: np.ndarray
    action_exponent: float
    dt: float
    substeps: int
    obs_dim: int


class State(NamedTuple):
    """A batch of env states (see the module docstring)."""

    x: np.ndarray
    target: np.ndarray
    held: np.ndarray
    delta_v: np.ndarray
    t: np.ndarray | None = None


class Step(NamedTuple):
    """What :func:`step` returns for a batch of n envs.

    Attributes:
        state: the new :class:`State`.
        observation: (n, obs_dim) float32.
        reward: (n,) float64, the sum of ``terms``.
        terms: (n, N_TERMS) float64, in the order of :data:`TERM_NAMES`.
        terminated: (n,) bool.
        reason: (n,) int64 bit flags (:data:`REASONS`), 0 when not terminated.
        is_success: (n,) bool: the success tolerances have held for the hold time.
        record: (n, RECORD_SIZE) float64: reward, terms, position error [m], speed |v| [m/s],
            attitude error [deg], rate |w_r| [deg/s], distance to the leader [m].
        action: (n, 6) float64, the command that was applied in units of the actuator limits
            (the action clipped to [-1, 1], then mapped by ``sign(a) |a|^k``).
    """

    state: State
    observation: np.ndarray
    reward: np.ndarray
    terms: np.ndarray
    terminated: np.ndarray
    reason: np.ndarray
    is_success: np.ndarray
    record: np.ndarray
    action: np.ndarray


def make_params(config: EnvConfig) -> Params:
    """Derive :class:`Params` from a validated :class:`EnvConfig`."""
    sc = config.scenario
    model = sc.model_params().pack()
    act = sc.actuators
    scale = np.array([act.max_force] * 3 + [act.max_torque] * 3)
    c = np.array([float(get(config)) for _, get, _ in COEFFICIENTS])
    obs_dim = (OBS_BASE + (OBS_TARGET if config.task.randomize_target else 0)
               + (OBS_GUIDANCE if config.observation.guidance_features else 0)
               + (OBS_TIME if config.observation.time_to_go else 0))
    return Params(config, model, c, scale, float(act.action_exponent), float(sc.dt),
                  int(sc.substeps), obs_dim)


def observation_bounds(params: Params):
    """(low, high) float32 arrays of the observation Box."""
    clip = params.coef[K.O_CLIP]
    high = np.ones(params.obs_dim, dtype=np.float32)
    for b, start in observation_blocks(params):
        if b.name in CLIPPED_FEATURES:
            high[start:start + b.size] = clip
    return -high, high


def observation_blocks(params: Params):
    """The :data:`OBSERVATION` blocks present in this env's observation, with their offsets:
    a list of (block, start). An absent optional group (:data:`OPTIONAL_GROUPS`) shifts the
    blocks after it forward by its length."""
    out = []
    for b in OBSERVATION.blocks:
        shift, present = 0, True
        for lo, hi, switch in OPTIONAL_GROUPS:
            on = params.coef[switch] != 0.0
            if hi <= b.start and not on:
                shift += hi - lo
            elif lo <= b.start < hi:
                present = on
        if present:
            out.append((b, b.start - shift))
    assert sum(b.size for b, _ in out) == params.obs_dim
    return out


# --- start states ---------------------------------------------------------------------------------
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
    independent of the batch size."""
    orbit = params.config.scenario.orbit
    deg = math.pi / 180.0
    mu = params.model[L.MU]
    e, a = orbit.eccentricity, orbit.semi_major_axis
    l = a * (1.0 - e * e)
    h = math.sqrt(mu * l)
    cO, sO = math.cos(orbit.raan_deg * deg), math.sin(orbit.raan_deg * deg)
    ci, si = math.cos(orbit.inclination_deg * deg), math.sin(orbit.inclination_deg * deg)
    u = orbit.argp_deg * deg + nu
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
    cfg = params.config
    task, sc = cfg.task, cfg.scenario
    n = len(rngs)
    deg = math.pi / 180.0
    D = np.array([_draw(g, cfg) for g in rngs]).reshape(n, DRAW_SIZE)
    x = np.zeros((n, L.STATE_SIZE))
    r, v = leader_orbit_states(params, D[:, D_NU] * deg)
    x[:, L.R_L], x[:, L.V_L] = r, v
    x[:, L.P] = np.asarray(task.start_position) + D[:, D_POS] * task.start_position_noise
    x[:, L.Q_L] = (1.0, 0.0, 0.0, 0.0)
    x[:, L.Q_R] = rotvec_to_quat(D[:, D_ATT] * (task.start_attitude_noise_deg * deg))
    x[:, L.W_R] = D[:, D_RATE] * (task.start_rate_noise_deg * deg)
    model = np.broadcast_to(params.model[-1] if params.model.ndim == 2 else params.model,
                            (n, L.PARAM_SIZE))
    x[:, L.V] = co_moving_velocity(x, model) + D[:, D_VEL] * task.start_velocity_noise
    if sc.leader_attitude != "lvlh":
        # the leader body starts aligned with LVLH (turning with it when rigid)
        x[:, L.Q_L] = dcm_to_quat(lvlh_basis(r, v))
        if sc.leader_attitude == "rigid":
            x[:, L.W_L] = leader_kinematics(x, model)["w"]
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
        angle = D[:, D_TARGET_ANGLE] * (task.target_attitude_range_deg * deg)
        dq = rotvec_to_quat(axis * angle[:, None])
        target[:, 3:] = quat_mul(np.asarray(task.target_quaternion), dq)
    return State(x, target, np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=np.int64))


# --- input validation (formation_env.validation; the old private names kept for its callers) --
_short, _first, _real_array, _is_int, _norms = short, first, real_array, is_int, norms
_FIELD_OF = FIELD_OF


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


# --- the compiled pass ---------------------------------------------------------------------------
def input_of_action(action, scale, k: float) -> np.ndarray:
    """The action map: the input U [N, N m] of actions (..., 6) in [-1, 1] (clipped to it),
    ``U = scale * sign(a) |a|^k`` with ``scale`` (6,) the actuator limits -- what
    :func:`prepare_action` computes inside the compiled step, for code outside it."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    return scale * (a if k == 1.0 else np.sign(a) * np.abs(a) ** k)


def action_of_input(u, scale, k: float) -> np.ndarray:
    """The inverse of :func:`input_of_action`: the action (..., 6) in [-1, 1] that applies the
    input u [N, N m] (saturated at the actuator limits ``scale``). Controllers and
    open-loop replays go through it, so none re-derives the limits or the exponent."""
    frac = np.clip(np.asarray(u, dtype=float) / scale, -1.0, 1.0)
    return frac if k == 1.0 else np.sign(frac) * np.abs(frac) ** (1.0 / k)


@njit(cache=True)
def prepare_action(A, scale, k, clipped, U):
    """Clip A (n, 6) to [-1, 1], map by ``sign(a) |a|^k`` into ``clipped`` (the applied fraction
    of the limits) and scale into U; return the non-finite count."""
    bad = 0
    for i in range(A.shape[0]):
        for j in range(6):
            a = A[i, j]
            if not np.isfinite(a):
                bad += 1
                a = 0.0
            elif a > 1.0:
                a = 1.0
            elif a < -1.0:
                a = -1.0
            if k != 1.0:
                a = math.copysign(abs(a) ** k, a)
            clipped[i, j] = a
            U[i, j] = a * scale[j]
    return bad


_prepare_action = prepare_action  # the old private name


@njit(cache=True, inline="always")
def _clip(v, c):
    return c if v > c else (-c if v < -c else v)


_NX = L.STATE_SIZE
# int offsets of the observation features for the compiled pass
(_O_E_P, _O_V, _O_Q_E, _O_W_R, _O_PHASE, _O_E_P_FINE, _O_V_FINE, _O_PHI_FINE, _O_W_R_FINE,
 _O_TARGET_P, _O_TARGET_Q, _O_V_GUIDE, _O_W_GUIDE, _O_V_GUIDE_FINE,
 _O_W_GUIDE_FINE, _O_TIME) = (b.start for b in OBSERVATION.blocks)
_OBS_TARGET, _OBS_GUIDANCE = OBS_TARGET, OBS_GUIDANCE
_RL, _VL = L.R_L.start, L.V_L.start
_P, _V, _QR, _WR = L.P.start, L.V.start, L.Q_R.start, L.W_R.start


@njit(cache=True, inline="always")
def _restore_nonfinite(x, X0, i):
    """Replace a state x with a non-finite entry by X0[i] (in place); return whether x was
    finite."""
    for j in range(_NX):
        if not np.isfinite(x[j]):
            for k in range(_NX):
                x[k] = X0[i, k]
            return False
    return True


@njit(cache=True, inline="always")
def _canonical(e0, e1, e2, e3):
    """q ~ -q: the scalar part made non-negative, ties (eta = 0) broken on the vector part."""
    if e0 < 0.0 or (e0 == 0.0 and (e1 < 0.0 or (e1 == 0.0 and (
            e2 < 0.0 or (e2 == 0.0 and e3 < 0.0))))):
        return -e0, -e1, -e2, -e3
    return e0, e1, e2, e3


@njit(cache=True, inline="always")
def _attitude_error(x, t):
    """q_e = conj(q_d) (x) q_r (follower body relative to the desired body, canonical, unit),
    its angle theta [rad] and rotation vector phi [rad]."""
    a0, a1, a2, a3 = t[3], -t[4], -t[5], -t[6]
    b0, b1, b2, b3 = x[_QR], x[_QR + 1], x[_QR + 2], x[_QR + 3]
    e0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
    e1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
    e2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
    e3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
    e0, e1, e2, e3 = _canonical(e0, e1, e2, e3)
    nq = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)
    e0, e1, e2, e3 = e0 / nq, e1 / nq, e2 / nq, e3 / nq
    s = math.sqrt(e1 * e1 + e2 * e2 + e3 * e3)
    theta = 2.0 * math.atan2(s, e0)
    k = theta / s if s > 1e-12 else 2.0 / e0
    return (e0, e1, e2, e3), theta, (k * e1, k * e2, k * e3)


@njit(cache=True, inline="always")
def _norm3(m):
    return math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])


@njit(cache=True, inline="always")
def _dense_terms(c, a, d, theta, vel_mis, rate_mis, arrived, within, closing):
    """The dense reward terms (t_pos, t_att, t_vel, t_rate, t_pk, t_ak, t_ctrl) and the
    delta-v increment |F| dt / m_f [m/s]; vel_mis, rate_mis the norms of the guidance errors;
    ``arrived``: the arrival time has come (the position terms and the hold bonus count);
    ``within``: inside every success tolerance; ``closing``: |e_p| before the step minus
    after it [m] (the progress term's)."""
    t_pos, t_pk = 0.0, 0.0
    if arrived:
        t_pos = -c[K.W_POS] * d / c[K.S_POS]
        t_pk = c[K.KP1] * math.exp(-d / c[K.SP1]) + c[K.KP2] * math.exp(-d / c[K.SP2])
        if within and c[K.HOLD_BONUS] != 0.0:
            t_pk += c[K.HOLD_BONUS]
    if c[K.PROGRESS] != 0.0:
        t_pos += c[K.PROGRESS] * closing
    t_att = -c[K.W_ATT] * theta / math.pi
    t_vel = -c[K.W_VEL] * vel_mis / c[K.S_VEL]
    t_rate = -c[K.W_RATE] * rate_mis / c[K.S_RATE]
    t_ak = c[K.KA1] * math.exp(-theta / c[K.SA1]) + c[K.KA2] * math.exp(-theta / c[K.SA2])
    af = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    at = math.sqrt(a[3] ** 2 + a[4] ** 2 + a[5] ** 2)
    ddv = c[K.F_SCALE] * af * c[K.DT] / c[K.M_F]
    t_ctrl = -(c[K.W_FORCE] * af + c[K.W_TORQUE] * at)
    if c[K.FUEL_W] != 0.0:
        t_ctrl -= c[K.FUEL_W] * ddv
    return (t_pos, t_att, t_vel, t_rate, t_pk, t_ak, t_ctrl), ddv


@njit(cache=True, inline="always")
def _end_code(c, dl, d, rate, finite):
    """The termination bit flags (:data:`REASONS`)."""
    code = 0
    if dl < c[K.KEEP_OUT]:
        code |= COLLISION
    if d > c[K.ESCAPE]:
        code |= ESCAPE
    if rate > c[K.MAX_RATE]:
        code |= TUMBLING
    if not finite:
        code |= NONFINITE
    return code


@njit(cache=True, inline="always")
def _orbital_phase(x, mu):
    """:func:`formation_env.dynamics.orbit.orbital_phase` of the leader's state in x."""
    return orbital_phase(x[_RL], x[_RL + 1], x[_RL + 2], x[_VL], x[_VL + 1], x[_VL + 2], mu)


@njit(cache=True, inline="always")
def _put_clipped(o, off, v, scale, clip):
    """o[off:off+3] = v / scale, clipped to +-clip (a coarse feature)."""
    o[off] = _clip(v[0] / scale, clip)
    o[off + 1] = _clip(v[1] / scale, clip)
    o[off + 2] = _clip(v[2] / scale, clip)


@njit(cache=True, inline="always")
def _put_tanh(o, off, v, scale):
    """o[off:off+3] = tanh(v / scale) (a fine feature)."""
    o[off] = math.tanh(v[0] / scale)
    o[off + 1] = math.tanh(v[1] / scale)
    o[off + 2] = math.tanh(v[2] / scale)


@njit(cache=True, inline="always")
def _put4(o, off, q):
    o[off], o[off + 1], o[off + 2], o[off + 3] = q


@njit(cache=True, inline="always")
def _write_time_to_go(o, c, steps):
    """The time-to-go features at ``steps`` steps since the reset, after the groups before
    them that are present."""
    off = _O_TIME
    if c[K.RANDOMIZE] == 0.0:
        off -= _OBS_TARGET
    if c[K.GUIDANCE_OBS] == 0.0:
        off -= _OBS_GUIDANCE
    o[off] = (c[K.T_LIMIT] - steps) / c[K.T_LIMIT]
    o[off + 1] = (c[K.ARRIVAL] - steps) / c[K.T_LIMIT]


@njit(cache=True, inline="always")
def _write_observation(o, c, t, e, vel, q_e, w, phi, phase, gv, gw):
    """The observation row (laid out as :data:`OBSERVATION`; gv, gw the guidance errors; the
    time-to-go features are written by :func:`_write_time_to_go`)."""
    clip = c[K.O_CLIP]
    _put_clipped(o, _O_E_P, e, c[K.O_POS], clip)
    _put_clipped(o, _O_V, vel, c[K.O_VEL], clip)
    _put4(o, _O_Q_E, q_e)
    _put_clipped(o, _O_W_R, w, c[K.O_RATE], clip)
    o[_O_PHASE] = _clip(phase[0], 1.0)
    o[_O_PHASE + 1] = _clip(phase[1], 1.0)
    _put_tanh(o, _O_E_P_FINE, e, c[K.F_POS])
    _put_tanh(o, _O_V_FINE, vel, c[K.F_VEL])
    _put_tanh(o, _O_PHI_FINE, phi, c[K.F_ANG])
    _put_tanh(o, _O_W_R_FINE, w, c[K.F_RATE])
    if c[K.RANDOMIZE] != 0.0:
        _put_clipped(o, _O_TARGET_P, (t[0], t[1], t[2]), c[K.O_TARGET], clip)
        _put4(o, _O_TARGET_Q, _canonical(t[3], t[4], t[5], t[6]))
    if c[K.GUIDANCE_OBS] != 0.0:
        shift = 0 if c[K.RANDOMIZE] != 0.0 else _OBS_TARGET
        _put_clipped(o, _O_V_GUIDE - shift, gv, c[K.O_VEL], clip)
        _put_clipped(o, _O_W_GUIDE - shift, gw, c[K.O_RATE], clip)
        _put_tanh(o, _O_V_GUIDE_FINE - shift, gv, c[K.F_VEL])
        _put_tanh(o, _O_W_GUIDE_FINE - shift, gw, c[K.F_RATE])


@njit(cache=True, inline="always")
def _evaluate_one(X0, x, A, T, i, held0, dv0, t0, c, first, o, r):
    """Env i of :func:`_evaluate` (x, o, r its rows of X, obs, rec); returns (reason, success,
    held, delta_v, steps since the reset). Rows of X0, A and T are read in place (a view per
    row costs numba a reference count)."""
    finite = _restore_nonfinite(x, X0, i)
    t = (T[i, 0], T[i, 1], T[i, 2], T[i, 3], T[i, 4], T[i, 5], T[i, 6])
    a = (A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5])
    e = (x[_P] - t[0], x[_P + 1] - t[1], x[_P + 2] - t[2])
    d = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    vel = (x[_V], x[_V + 1], x[_V + 2])
    speed = math.sqrt(vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2])
    q_e, theta, phi = _attitude_error(x, t)
    w = (x[_WR], x[_WR + 1], x[_WR + 2])
    rate = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    gv = guidance_error(vel, c[K.K_P], c[K.V_MAX], e, d)
    gw = guidance_error(w, c[K.K_Q], c[K.W_MAX], phi, theta)
    steps = 0 if first else t0 + 1
    within = (d <= c[K.TOL_P] and speed <= c[K.TOL_V] and theta <= c[K.TOL_A]
              and rate <= c[K.TOL_W])
    closing = 0.0
    if c[K.PROGRESS] != 0.0:
        closing = math.sqrt((X0[i, _P] - t[0]) ** 2 + (X0[i, _P + 1] - t[1]) ** 2
                            + (X0[i, _P + 2] - t[2]) ** 2) - d
    terms, ddv = _dense_terms(c, a, d, theta, _norm3(gv), _norm3(gw), steps >= c[K.ARRIVAL],
                              within, closing)
    dense = terms[0] + terms[1] + terms[2] + terms[3] + terms[4] + terms[5] + terms[6]
    dl = math.sqrt(x[_P] * x[_P] + x[_P + 1] * x[_P + 1] + x[_P + 2] * x[_P + 2])
    code = _end_code(c, dl, d, rate, finite)
    t_term = 0.0
    if code != 0 and not first:
        # never pays: worse than receiving min(r, 0) forever, by the largest reward forever
        t_term = terminal_penalty(dense, c[K.R_MAX], c[K.GAMMA])
    if first:
        h = 0
        dvi = 0.0
    else:
        h = held0 + 1 if within else 0
        dvi = dv0 + ddv
    r[R_REWARD] = dense + t_term
    # the terms in the order of TERM_NAMES (the terminal term last)
    (r[R_TERMS0], r[R_TERMS0 + 1], r[R_TERMS0 + 2], r[R_TERMS0 + 3], r[R_TERMS0 + 4],
     r[R_TERMS0 + 5], r[R_TERMS0 + 6]) = terms
    r[R_TERMS0 + N_TERMS - 1] = t_term
    r[R_POS_ERR] = d
    r[R_VEL_ERR] = speed
    r[R_ATT_ERR] = theta * (180.0 / math.pi)
    r[R_RATE_ERR] = rate * (180.0 / math.pi)
    r[R_DIST_LEADER] = dl
    _write_observation(o, c, t, e, vel, q_e, w, phi, _orbital_phase(x, c[K.MU]), gv, gw)
    if c[K.TIME_OBS] != 0.0:
        _write_time_to_go(o, c, steps)
    return code, h >= c[K.HOLD_STEPS] and code == 0, h, dvi, steps


@njit(cache=True, inline="always")
def _finish_row(X0, X, A, T, held0, dv0, t0, c, first, obs, rec, ints, flags, dv, i):
    """Evaluate env i (:func:`_evaluate_one`) into its columns of the outputs (``ints`` rows:
    reason, held, steps since the reset; ``flags`` rows: terminated, success)."""
    code, ok, h, dvi, steps = _evaluate_one(X0, X[i], A, T, i, held0[i], dv0[i], t0[i], c, first,
                                            obs[i], rec[i])
    ints[0, i] = code
    ints[1, i] = h
    ints[2, i] = steps
    flags[0, i] = code != 0
    flags[1, i] = ok
    dv[i] = dvi


@njit(cache=True)
def _evaluate(X0, X, A, T, held0, dv0, t0, c, first, obs, rec, ints, flags, dv):
    """Post-step evaluation of each env (in place on the fresh outputs).

    X0 (n, 26) the states before the step, X (n, 26) after it (a non-finite row is replaced by
    its X0 row); A (n, 6) the clipped action; T (n, 7) targets; held0, dv0, t0 the previous
    counters (t: steps since the reset);
    c the coefficient vector; ``first`` marks a reset (no termination reward, counters zeroed).
    Outputs: obs (n, obs_dim), rec (n, RECORD_SIZE), ints (3, n) reason, held and t, flags (2, n)
    terminated and success, dv (n,).
    """
    for i in range(X.shape[0]):
        _finish_row(X0, X, A, T, held0, dv0, t0, c, first, obs, rec, ints, flags, dv, i)


#: Work rows of one RK4 row (x, xt, k1, k2, k3, k4 of :func:`kernel._rk4_row`).
_WORK_ROWS = 6


@njit(cache=True)
def _finish_rows(X0, X, A, T, held0, dv0, t0, c, first, obs, rec, ints, flags, dv, lo, hi):
    """:func:`_finish_row` of rows lo..hi-1. Not inlined where it is called in parallel: numba's
    parallel array analysis trips on the evaluation's tuple code."""
    for i in range(lo, hi):
        _finish_row(X0, X, A, T, held0, dv0, t0, c, first, obs, rec, ints, flags, dv, i)


@njit(cache=True, inline="always")
def _advance_rows(X0, U, P, h, substeps, A, T, held0, dv0, t0, c, X, obs, rec, ints, flags, dv,
                  lo, hi):
    """RK4 then evaluation of rows lo..hi-1 (at most :data:`_CHUNK` rows: evaluated while
    their states are still in cache)."""
    w = np.empty((_WORK_ROWS, X0.shape[1]))
    for i in range(lo, hi):
        kernel._rk4_row(X0, U, P, i, h, substeps, X, w[0], w[1], w[2], w[3], w[4], w[5])
    _finish_rows(X0, X, A, T, held0, dv0, t0, c, False, obs, rec, ints, flags, dv, lo, hi)


def _advance_of(parallel: bool, name: str):
    """The compiled step, on the calling thread (``parallel`` False) or with its chunks of rows
    over all threads (True; rows are independent: the same results bit for bit): one body,
    compiled twice. Each variant is its own function object with its own name (``name``: the
    file of its on-disk cache) and closure cell (``chunks``: range or prange, in the cache's
    index key), so the two never share a cache entry."""
    chunks = prange if parallel else range

    def advance_(X0, A_in, scale, k, P, dt, substeps, T, held0, dv0, t0, c, X, A, obs, rec, ints,
                 flags, dv):
        n = X0.shape[0]
        U = np.empty((n, 6))
        bad = prepare_action(A_in, scale, k, A, U)
        if bad:
            return bad
        for ch in chunks((n + _CHUNK - 1) // _CHUNK):
            _advance_rows(X0, U, P, dt / substeps, substeps, A, T, held0, dv0, t0, c, X, obs, rec,
                          ints, flags, dv, ch * _CHUNK, min(n, (ch + 1) * _CHUNK))
        return 0

    advance_.__name__ = advance_.__qualname__ = name
    advance_.__doc__ = (
        "One control step of every env" + (" (chunks of rows over all threads)" if parallel
                                           else " on the calling thread")
        + ": the action map of ``A_in`` into A (:func:`prepare_action`), RK4 "
        "(:func:`kernel.rk4_batch`'s rows) and :func:`_evaluate`'s rows, in one compiled call. "
        "Returns the count of non-finite action entries (> 0: nothing stepped, the outputs are "
        "garbage).")
    return njit(cache=True, parallel=parallel)(advance_)


_advance_serial = _advance_of(False, "_advance_serial")
_advance_parallel = _advance_of(True, "_advance_parallel")


#: Rows per parallel chunk (each chunk allocates its work rows once).
_CHUNK = 16


def advance(X0, A_in, scale, k, P, dt, substeps, T, held0, dv0, t0, c, X, A, obs, rec, ints,
            flags, dv):
    """The compiled step of :func:`step` (one call for all rows; see :func:`_advance_serial`):
    batches of ``kernel.PARALLEL_MIN_ROWS`` rows or more run on all threads, as
    :func:`kernel.rk4_batch` does."""
    if X0.shape[0] < kernel.PARALLEL_MIN_ROWS or numba.config.NUMBA_NUM_THREADS < 2:
        return _advance_serial(X0, A_in, scale, k, P, dt, substeps, T, held0, dv0, t0, c, X, A,
                               obs, rec, ints, flags, dv)
    with kernel.PARALLEL_LOCK:
        return _advance_parallel(X0, A_in, scale, k, P, dt, substeps, T, held0, dv0, t0, c, X,
                                 A, obs, rec, ints, flags, dv)


def _outputs(x0, obs_dim):
    """Fresh output arrays of a step of the n states x0: X, A, obs, rec, ints, flags, dv."""
    n = x0.shape[0]
    return (np.empty_like(x0), np.empty((n, 6)), np.empty((n, obs_dim), dtype=np.float32),
            np.empty((n, RECORD_SIZE)), np.empty((3, n), dtype=np.int64),
            np.empty((2, n), dtype=np.bool_), np.empty(n))


def _result(target, x, clipped, obs, rec, ints, flags, dv) -> Step:
    """The :class:`Step` of filled outputs (views of rec, ints and flags)."""
    return Step(State(x, target, ints[1], dv, ints[2]), obs, rec[:, R_REWARD],
                rec[:, R_TERMS0:R_TERMS0 + N_TERMS], flags[0], ints[0], flags[1], rec, clipped)


def _steps(state: State) -> np.ndarray:
    """``state.t``, the steps since the reset (zeros where a State was built without it)."""
    return state.t if state.t is not None else np.zeros(state.x.shape[0], dtype=np.int64)


def _run(x0, x, clipped, state: State, params: Params, first):
    """Evaluate the states x (n, 26) reached from x0 under the applied action ``clipped``
    (``first``: a reset) into a :class:`Step`; x is written in place (non-finite rows)."""
    _, _, obs, rec, ints, flags, dv = _outputs(x0, params.obs_dim)
    _evaluate(x0, x, clipped, state.target, state.held, state.delta_v, _steps(state), params.coef,
              first, obs, rec, ints, flags, dv)
    return _result(state.target, x, clipped, obs, rec, ints, flags, dv)


def _model_rows(params: Params, x0):
    """params.model as (1 or n, PARAM_SIZE) rows for the n states x0 (one row is shared by
    every env: the kernel reads row 0), else ValueError."""
    model = params.model
    if model.ndim == 1:
        return model[None, :]
    n = x0.shape[0]
    if model.shape[0] not in (1, n):
        raise ValueError(f"params.model must have 1 or {n} rows, got {model.shape[0]}")
    return model


def step(state: State, action, params: Params) -> Step:
    """One control step of every env.

    ``action`` (n, 6) in [-1, 1] (force per axis then torque per axis, in units of the actuator
    limits, through the action map ``sign(a) |a|^k``, k = ``scenario.actuators.action_exponent``);
    finite values outside [-1, 1] are clipped, a non-finite value is a ValueError.
    The force is in the axes of ``scenario.actuators.force_frame``, the torque in body axes.
    """
    x0 = state.x
    n = x0.shape[0]
    a = check_action(action, n)
    model = _model_rows(params, x0)
    out = _outputs(x0, params.obs_dim)
    if advance(x0, a, params.action_scale, params.action_exponent, model, params.dt,
               params.substeps, state.target, state.held, state.delta_v, _steps(state),
               params.coef, *out):
        raise ValueError(nonfinite_action_message(a))
    return _result(state.target, *out)


class StepBuffers:
    """Reusable outputs of :func:`step_into` for n envs: a cheaper :func:`step` for an adapter
    that owns its state and copies what it hands out.

    The :class:`Step` objects are built once (views of the buffers); each :func:`step_into`
    overwrites the buffers of the Step it returns, except the physical state, which alternates
    between two buffers (the step reads one and writes the other). So a returned Step is valid
    until the next :func:`step_into` with these buffers; its ``state`` until the one after.
    A copy (pickle, deepcopy) gets fresh buffers (copied views would no longer share them).

    Args:
        n: batch size; obs_dim: observation length (``Params.obs_dim``).
    """

    def __init__(self, n: int, obs_dim: int):
        self.shape = (n, obs_dim)
        x = np.empty((2, n, L.STATE_SIZE))
        self.x = (x[0], x[1])
        self.out = _outputs(self.x[0], obs_dim)[1:]  # A, obs, rec, ints, flags, dv
        self.steps = [_result(None, xb, *self.out) for xb in self.x]
        # per output buffer: the last (state, params, compiled step, its arguments after the
        # action) of step_into into it -- the state alternates between two Step objects, so
        # both are reused step after step and only a reset or a new target rebuilds them
        self.calls: list[tuple | None] = [None, None]

    def call(self, state: State, params: Params, b: int) -> tuple:
        """``(compiled step, its arguments after the action)`` of a step from ``state`` into
        buffer ``b`` (built once per state and params object, then reused)."""
        c = self.calls[b]
        if c is None or c[0] is not state or c[1] is not params:
            x0 = state.x
            fn = _advance_serial if x0.shape[0] < kernel.PARALLEL_MIN_ROWS else advance
            rest = (params.action_scale, params.action_exponent, _model_rows(params, x0),
                    params.dt, params.substeps, state.target, state.held, state.delta_v,
                    _steps(state), params.coef, self.x[b], *self.out)
            c = self.calls[b] = (state, params, fn, rest)
        return c[2], c[3]

    def __reduce__(self):
        return StepBuffers, self.shape


#: Action dtypes the compiled step reads as they are (float32 converts to float64 exactly).
_STEP_DTYPES = (np.dtype(np.float64), np.dtype(np.float32))


def step_into(state: State, action, params: Params, buffers: StepBuffers) -> Step:
    """:func:`step` into ``buffers`` (see :class:`StepBuffers`): the same results bit for bit,
    without allocating. ``state`` may be the state of a Step of these buffers; ``action`` a
    float32 or float64 (n, 6) array is read as it is (float32 values convert exactly), anything
    else goes through :func:`check_action`."""
    x0 = state.x
    a = action
    if not (type(a) is np.ndarray and a.dtype in _STEP_DTYPES and a.shape == (x0.shape[0], 6)):
        a = check_action(a, x0.shape[0])
    b = 1 if x0 is buffers.x[0] else 0
    fn, rest = buffers.call(state, params, b)
    if fn(x0, a, *rest):
        raise ValueError(nonfinite_action_message(a))
    res = buffers.steps[b]
    if res.state.target is not state.target:  # a new episode's targets: rebuilt once
        res = buffers.steps[b] = res._replace(state=res.state._replace(target=state.target))
    return res


def evaluate_initial(state: State, params: Params) -> Step:
    """Observation and reward terms of start states (zero action, no termination reward)."""
    n = state.x.shape[0]
    x = state.x.copy()
    z = np.zeros((n, 6))
    return _run(state.x, x, z, state, params, True)


def observation(state: State, params: Params) -> np.ndarray:
    """The observation (n, obs_dim) float32 of states."""
    return evaluate_initial(state, params).observation


def reward(state: State, action, next_state: State, params: Params):
    """``(reward (n,), terms (n, N_TERMS))`` of the transition state -> next_state under action
    (the termination reward included when next_state is terminal)."""
    n = state.x.shape[0]
    clipped = np.empty((n, 6))
    a = check_action(action, n)
    if prepare_action(a, params.action_scale, params.action_exponent, clipped, np.empty((n, 6))):
        raise ValueError(nonfinite_action_message(a))
    st = State(next_state.x, next_state.target, state.held, state.delta_v, state.t)
    res = _run(state.x, next_state.x.copy(), clipped, st, params, False)
    return res.reward, res.terms


def terminal(state: State, params: Params):
    """``(terminated (n,) bool, reason (n,) int64 bit flags)`` of states."""
    res = evaluate_initial(state, params)
    return res.reason != 0, res.reason


def _reason_names(code: int) -> str:
    return "+".join(name for bit, name in REASONS.items() if code & bit)


_REASON_NAMES = tuple(_reason_names(c) for c in range(16))


def reason_names(code: int) -> str:
    """``"collision"``, ``"escape"``, ... joined with ``"+"``; ``""`` for 0."""
    return _REASON_NAMES[code]


# --- the realistic step's compiled pieces (formation_env.realism) --------------------------------
# The default step (advance) is not touched: these run only when a navigation, actuator or
# dispersion option is on.
@njit(cache=True)
def _advance_given_input(X0, U, A, P, dt, substeps, T, held0, dv0, t0, c, X, obs, rec, ints,
                         flags, dv):
    """RK4 and evaluation of every row (on the calling thread) under a given input U (n, 6)
    [N, N m] instead of the action map of the command: the delivered force and torque of an
    imperfect actuator. A (n, 6) is the applied command in units of the limits (what the reward's
    effort term and the delta-v count)."""
    n = X0.shape[0]
    for ch in range((n + _CHUNK - 1) // _CHUNK):
        _advance_rows(X0, U, P, dt / substeps, substeps, A, T, held0, dv0, t0, c, X, obs, rec,
                      ints, flags, dv, ch * _CHUNK, min(n, (ch + 1) * _CHUNK))


def step_given_input(state: State, applied, U, params: Params, model) -> Step:
    """One control step of every env under the delivered input ``U`` (n, 6) [N, N m] (in the
    axes of ``force_frame`` and body axes), the physics of the (n, PARAM_SIZE) rows ``model``
    (the envs' true parameters); ``applied`` (n, 6) the command in units of the actuator limits
    (:attr:`Step.action`, priced by the reward's effort term and counted in the delta-v). The
    observation is that of the true state (:func:`observe` gives one of another state)."""
    x0 = state.x
    out = _outputs(x0, params.obs_dim)
    X, A = out[0], out[1]
    A[:] = applied
    _advance_given_input(x0, np.ascontiguousarray(U, dtype=np.float64), A,
                         np.ascontiguousarray(model), params.dt, params.substeps, state.target,
                         state.held, state.delta_v, _steps(state), params.coef, X, *out[2:])
    return _result(state.target, *out)


@njit(cache=True)
def _observe(X, T, steps, c, obs):
    """The observation rows of the states X (n, 26) with targets T at ``steps`` (n,) steps since
    the reset (the features of :func:`_evaluate_one`, without reward or termination)."""
    for i in range(X.shape[0]):
        x = X[i]
        t = (T[i, 0], T[i, 1], T[i, 2], T[i, 3], T[i, 4], T[i, 5], T[i, 6])
        e = (x[_P] - t[0], x[_P + 1] - t[1], x[_P + 2] - t[2])
        d = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        vel = (x[_V], x[_V + 1], x[_V + 2])
        q_e, theta, phi = _attitude_error(x, t)
        w = (x[_WR], x[_WR + 1], x[_WR + 2])
        gv = guidance_error(vel, c[K.K_P], c[K.V_MAX], e, d)
        gw = guidance_error(w, c[K.K_Q], c[K.W_MAX], phi, theta)
        o = obs[i]
        _write_observation(o, c, t, e, vel, q_e, w, phi, _orbital_phase(x, c[K.MU]), gv, gw)
        if c[K.TIME_OBS] != 0.0:
            _write_time_to_go(o, c, steps[i])


def observe(x, target, steps, params: Params) -> np.ndarray:
    """The observation (n, obs_dim) float32 that states ``x`` (n, 26) with targets (n, 7) give
    at ``steps`` (n,) steps since the reset: a measured state's (the reward and termination
    stay the true state's)."""
    obs = np.empty((x.shape[0], params.obs_dim), dtype=np.float32)
    _observe(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(target),
             np.ascontiguousarray(steps, dtype=np.int64), params.coef, obs)
    return obs
