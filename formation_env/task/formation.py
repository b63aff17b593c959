"""The default task of Formation6DOF: reach and hold a target pose relative to the leader.

Everything the step needs to know about the task, defined once:

* the reward terms (:data:`TERM_NAMES`, the order of ``Step.terms``) and the termination reasons
  (:data:`REASONS`, bit flags);
* the observation layout (:data:`OBSERVATION`, its ``O_*`` blocks and optional groups
  :data:`OPTIONAL_GROUPS`) and the per-step record (:data:`RECORD`, ``R_*``);
* the packed coefficient vector the compiled pass reads (:data:`COEFFICIENTS`, indexed by the
  IntEnum :data:`K`: ``c[K.TOL_P]``) and the observation length of a config
  (:func:`observation_size`);
* the compiled evaluation of one env after a step (:func:`evaluate_one`: reward terms,
  termination, success, record, observation) and of its observation alone
  (:func:`observe_one`), both numba ``inline="always"`` functions that the batch loops of
  :mod:`formation_env.stepping` inline.

The formulas shared with other code (the guidance law, the hold and arrival step counts, the
termination reward) and the compiled building blocks of any task's evaluation (the attitude
error, the feature writers: :mod:`formation_env.task.features`) live beside this module in
:mod:`formation_env.task`; a new task is a new module here with the same pieces. Numba caches a
compiled function on its own file only: the functions here are compiled into
:mod:`formation_env.stepping`'s, so after editing this module or those it inlines delete
``formation_env/__pycache__`` (or touch ``stepping.py``).

Units are SI (angles in rad) except where a name says ``_deg``.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from formation_env.dynamics import layout as L
from formation_env.task.features import (
    attitude_error,
    canonical,
    clamp,
    leader_phase,
    norm3,
    put4,
    put_clipped,
    put_tanh,
    restore_nonfinite,
    target_row,
)
from formation_env.task.guidance import guidance_error
from formation_env.task.hold import arrival_steps, hold_steps
from formation_env.task.terminal import terminal_penalty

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


def _reason_names(code: int) -> str:
    return "+".join(name for bit, name in REASONS.items() if code & bit)


_REASON_NAMES = tuple(_reason_names(c) for c in range(16))


def reason_names(code: int) -> str:
    """``"collision"``, ``"escape"``, ... joined with ``"+"``; ``""`` for 0."""
    return _REASON_NAMES[code]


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


def coefficients(config) -> np.ndarray:
    """The packed coefficient vector (len(K),) float64 of a validated EnvConfig."""
    return np.array([float(get(config)) for _, get, _ in COEFFICIENTS])


def observation_size(config) -> int:
    """The observation length of a validated EnvConfig: :data:`OBS_BASE` plus each optional
    group it turns on."""
    return (OBS_BASE + (OBS_TARGET if config.task.randomize_target else 0)
            + (OBS_GUIDANCE if config.observation.guidance_features else 0)
            + (OBS_TIME if config.observation.time_to_go else 0))


def observation_blocks(params):
    """The :data:`OBSERVATION` blocks present in the observation of ``params``
    (:class:`formation_env.params.Params`), with their offsets: a list of (block, start). An
    absent optional group (:data:`OPTIONAL_GROUPS`) shifts the blocks after it forward by its
    length."""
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


def observation_bounds(params):
    """(low, high) float32 arrays of the observation Box of ``params``."""
    clip = params.coef[K.O_CLIP]
    high = np.ones(params.obs_dim, dtype=np.float32)
    for b, start in observation_blocks(params):
        if b.name in CLIPPED_FEATURES:
            high[start:start + b.size] = clip
    return -high, high


# --- the compiled evaluation of one env -----------------------------------------------------------
# int offsets of the observation features for the compiled pass
(_O_E_P, _O_V, _O_Q_E, _O_W_R, _O_PHASE, _O_E_P_FINE, _O_V_FINE, _O_PHI_FINE, _O_W_R_FINE,
 _O_TARGET_P, _O_TARGET_Q, _O_V_GUIDE, _O_W_GUIDE, _O_V_GUIDE_FINE,
 _O_W_GUIDE_FINE, _O_TIME) = (b.start for b in OBSERVATION.blocks)
_OBS_TARGET, _OBS_GUIDANCE = OBS_TARGET, OBS_GUIDANCE
_P, _V, _WR = L.P.start, L.V.start, L.W_R.start


class Errors(NamedTuple):
    """One env's errors from its target (built inside compiled code, read by field): t the
    target (p_d, q_d) 7-tuple; e = p - p_d [m] and d = |e|; vel = p_dot [m/s] and speed = |vel|;
    q_e the error quaternion (canonical, unit), theta its angle [rad], phi its rotation vector
    [rad]; w = w_r [rad/s] and rate = |w|; gv, gw the velocity and rate guidance errors."""

    t: tuple
    e: tuple
    d: float
    vel: tuple
    speed: float
    q_e: tuple
    theta: float
    phi: tuple
    w: tuple
    rate: float
    gv: tuple
    gw: tuple


@njit(cache=True, inline="always")
def errors(x, t, c):
    """The :class:`Errors` of the state x (26,) from the target t (7-tuple), c the coefficient
    vector (the guidance gains and limits)."""
    e = (x[_P] - t[0], x[_P + 1] - t[1], x[_P + 2] - t[2])
    d = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    vel = (x[_V], x[_V + 1], x[_V + 2])
    speed = math.sqrt(vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2])
    q_e, theta, phi = attitude_error(x, t)
    w = (x[_WR], x[_WR + 1], x[_WR + 2])
    rate = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    gv = guidance_error(vel, c[K.K_P], c[K.V_MAX], e, d)
    gw = guidance_error(w, c[K.K_Q], c[K.W_MAX], phi, theta)
    return Errors(t, e, d, vel, speed, q_e, theta, phi, w, rate, gv, gw)


@njit(cache=True, inline="always")
def dense_terms(c, a, d, theta, vel_mis, rate_mis, arrived, within, closing):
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
def end_code(c, dl, d, rate, finite):
    """The termination bit flags (:data:`REASONS`): dl the distance to the leader [m], d the
    position error [m], rate |w_r| [rad/s], ``finite`` whether the step's state was."""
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
def write_observation(o, c, err, x, steps):
    """The observation row o (obs_dim,) of the state x with the :class:`Errors` ``err`` at
    ``steps`` steps since the reset, laid out as :data:`OBSERVATION` (the optional groups
    present in c only)."""
    clip = c[K.O_CLIP]
    put_clipped(o, _O_E_P, err.e, c[K.O_POS], clip)
    put_clipped(o, _O_V, err.vel, c[K.O_VEL], clip)
    put4(o, _O_Q_E, err.q_e)
    put_clipped(o, _O_W_R, err.w, c[K.O_RATE], clip)
    phase = leader_phase(x, c[K.MU])
    o[_O_PHASE] = clamp(phase[0], 1.0)
    o[_O_PHASE + 1] = clamp(phase[1], 1.0)
    put_tanh(o, _O_E_P_FINE, err.e, c[K.F_POS])
    put_tanh(o, _O_V_FINE, err.vel, c[K.F_VEL])
    put_tanh(o, _O_PHI_FINE, err.phi, c[K.F_ANG])
    put_tanh(o, _O_W_R_FINE, err.w, c[K.F_RATE])
    t = err.t
    if c[K.RANDOMIZE] != 0.0:
        put_clipped(o, _O_TARGET_P, (t[0], t[1], t[2]), c[K.O_TARGET], clip)
        put4(o, _O_TARGET_Q, canonical(t[3], t[4], t[5], t[6]))
    if c[K.GUIDANCE_OBS] != 0.0:
        shift = 0 if c[K.RANDOMIZE] != 0.0 else _OBS_TARGET
        put_clipped(o, _O_V_GUIDE - shift, err.gv, c[K.O_VEL], clip)
        put_clipped(o, _O_W_GUIDE - shift, err.gw, c[K.O_RATE], clip)
        put_tanh(o, _O_V_GUIDE_FINE - shift, err.gv, c[K.F_VEL])
        put_tanh(o, _O_W_GUIDE_FINE - shift, err.gw, c[K.F_RATE])
    if c[K.TIME_OBS] != 0.0:
        _write_time_to_go(o, c, steps)


@njit(cache=True, inline="always")
def _write_record(r, terms, dense, t_term, err, dl):
    """The record row r (RECORD_SIZE,): reward, the terms in the order of TERM_NAMES (the
    terminal term last), the errors [m, m/s, deg, deg/s] and the distance dl to the leader."""
    r[R_REWARD] = dense + t_term
    (r[R_TERMS0], r[R_TERMS0 + 1], r[R_TERMS0 + 2], r[R_TERMS0 + 3], r[R_TERMS0 + 4],
     r[R_TERMS0 + 5], r[R_TERMS0 + 6]) = terms
    r[R_TERMS0 + N_TERMS - 1] = t_term
    r[R_POS_ERR] = err.d
    r[R_VEL_ERR] = err.speed
    r[R_ATT_ERR] = err.theta * (180.0 / math.pi)
    r[R_RATE_ERR] = err.rate * (180.0 / math.pi)
    r[R_DIST_LEADER] = dl


class Counters(NamedTuple):
    """One env's counters before a step (scalars): held the consecutive steps inside the
    success tolerances, delta_v [m/s] used so far, t the steps since the reset."""

    held: int
    delta_v: float
    t: int


@njit(cache=True, inline="always")
def evaluate_one(X0, x, A, T, i, prev, c, first, o, r):
    """Env i after a step: x (26,) its state after it (a non-finite x is replaced by X0[i], the
    state before it, and terminates), A (n, 6) the applied commands, T (n, 7) the targets,
    ``prev`` its :class:`Counters`, c the coefficient vector; ``first`` marks a reset (no
    termination reward, counters zeroed). Writes the observation row o and the record row r;
    returns (reason, success, held, delta_v, steps since the reset). Rows of X0, A and T are
    read in place (a view per row costs numba a reference count, as does reading an array
    field of a NamedTuple: the caller reads those once per batch)."""
    finite = restore_nonfinite(x, X0, i)
    t = target_row(T, i)
    err = errors(x, t, c)
    a = (A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5])
    steps = 0 if first else prev.t + 1
    d = err.d
    within = (d <= c[K.TOL_P] and err.speed <= c[K.TOL_V] and err.theta <= c[K.TOL_A]
              and err.rate <= c[K.TOL_W])
    closing = 0.0
    if c[K.PROGRESS] != 0.0:
        closing = math.sqrt((X0[i, _P] - t[0]) ** 2 + (X0[i, _P + 1] - t[1]) ** 2
                            + (X0[i, _P + 2] - t[2]) ** 2) - d
    terms, ddv = dense_terms(c, a, d, err.theta, norm3(err.gv), norm3(err.gw),
                             steps >= c[K.ARRIVAL], within, closing)
    dense = terms[0] + terms[1] + terms[2] + terms[3] + terms[4] + terms[5] + terms[6]
    dl = math.sqrt(x[_P] * x[_P] + x[_P + 1] * x[_P + 1] + x[_P + 2] * x[_P + 2])
    code = end_code(c, dl, d, err.rate, finite)
    t_term = 0.0
    if code != 0 and not first:
        # never pays: worse than receiving min(r, 0) forever, by the largest reward forever
        t_term = terminal_penalty(dense, c[K.R_MAX], c[K.GAMMA])
    if first:
        h = 0
        dvi = 0.0
    else:
        h = prev.held + 1 if within else 0
        dvi = prev.delta_v + ddv
    _write_record(r, terms, dense, t_term, err, dl)
    write_observation(o, c, err, x, steps)
    return code, h >= c[K.HOLD_STEPS] and code == 0, h, dvi, steps


@njit(cache=True, inline="always")
def observe_one(x, T, i, steps, c, o):
    """The observation row o of the state x (26,) with the target T[i] (T (n, 7)) at ``steps``
    steps since the reset: :func:`evaluate_one`'s features, without reward or termination."""
    write_observation(o, c, errors(x, target_row(T, i), c), x, steps)
