"""Imperfect navigation, actuators and spacecraft: the models behind ``scenario="realistic"``.

Every option is a field of ``scenario.navigation``, ``scenario.actuators`` or
``scenario.dispersion`` (:mod:`formation_env.config`), all off by default; with all of them off
the adapters never call this module and draw nothing more (the default env is bit for bit the
one without it). With any of them on, an adapter steps its envs through
:class:`formation_env.pipeline.RealisticPipeline`, which composes the stages below:

Spacecraft (per episode, ``scenario.dispersion``): the follower's true mass, inertia, centre of
pressure and drag coefficient are drawn uniformly around the nominal ``scenario.follower``
values at each reset and packed into that env's own row of the physics parameters
(``(n, PARAM_SIZE)``; the kernel reads one row per env). The nominal model is what the env
publishes to controllers (``plant.packed_model``, ``plant.model_params``): a model-based
controller keeps its nominal model, as a flight controller does.

Actuators (``scenario.actuators``), applied to the command a (the action clipped and mapped, in
units of the limits) in this order:

1. on-off thrusters (``pulse_width`` tau > 0): each force axis is a pair of opposed thrusters
   of thrust ``max_force`` fired for ``|a_F| dt``, rounded to a whole number of pulses of width
   tau (at most floor(dt / tau)); the delivered impulse per axis is a multiple of the minimum
   impulse bit ``max_force tau``. It is delivered as the mean force over the step (the RK4
   zero-order hold), not as a pulse within it: at 1 s steps, where the relative motion changes
   by a small fraction of a percent per step, the difference is second order;
2. per-episode thrust magnitude error and misalignment: F = R diag(1 + e) F_cmd, e_j ~
   U(-x, x) / 100 per axis (``thrust_error_pct``), R a rotation by an angle ~ U(0,
   ``misalignment_deg``) about a uniformly random axis, in the axes of ``force_frame``;
3. torque: the commanded torque plus a white noise of ``torque_noise`` [N m] 1-sigma per axis,
   held over the step.

The reward's effort term and the delta-v count the command after step 1 (the thrusters'
on-time: what burns propellant), ``Step.action`` is that command.

Navigation (``scenario.navigation``): the measured relative state is the true one plus a
per-episode bias b (normal, drawn at the reset) plus a white noise (normal, drawn every step):
p_m = p + b_p + n_p and v_m = v + b_v + n_v (LVLH axes), w_m = w_r + b_w + n_w (body axes),
q_m = q_r (x) q(b_a + n_a) (a small rotation, rotation vector in body axes). With ``delay``
the observation at step k shows the measurement made at step k - 1 (at the reset, the start
state's). The observation is that of the measured state (the leader's orbit, hence the orbital
phase, is taken as known); the reward, the termination and the success are computed on the
true state, and ``info["state"]`` is the true state. ``plant.state`` is the measured state: a
controller sees what the observation sees.

The ``realistic`` scenario's values are of the class of a carrier-phase differential GPS
relative navigation (centimetre position, millimetre-per-second velocity: Busse, Lightsey and
How, "Demonstration of adaptive extended Kalman filter for low Earth orbit formation estimation
using CDGPS", Navigation 50(2), 2003; the PRISMA flight results, D'Amico et al., "Navigation and
control of the PRISMA formation", Acta Astronautica 82, 2013), star trackers of a few arcsec to
about 0.01 deg and gyros of about 0.001 deg/s (Markley and Crassidis, "Fundamentals of
Spacecraft Attitude Determination and Control", Springer 2014, ch. 4), cold-gas thrusters with a
few per cent magnitude error, a fraction of a degree of misalignment and millisecond-class
minimum on-times (Wertz, Everett and Puschell, "Space Mission Engineering: The New SMAD", 2011,
ch. 18-19); see configs/envs/realistic.yml.

Random numbers: each env has its own generator for these models, spawned from its env's
generator's seed sequence when the env is seeded (``SeedSequence.spawn``, which draws nothing
from the env's generator: its start states are those of the default env with the same seed).
Per env and episode, in order: the :data:`EPISODE` numbers at the reset, then one :data:`NOISE`
row at the reset (the start state's measurement) and one per step. Same seed, same trajectory.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from formation_env import core
from formation_env.config import EnvConfig
from formation_env.dynamics import frames
from formation_env.dynamics import layout as L

_DEG = math.pi / 180.0

EPISODE = L.Layout("Random numbers of one env's episode, in draw order:")
E_THRUST = EPISODE.add("thrust", 3, "U(-1, 1)", "thrust magnitude error per force axis")
E_MIS_AXIS = EPISODE.add("misalignment_axis", 3, "N(0, 1)", "misalignment axis")
E_MIS_ANGLE = EPISODE.add("misalignment_angle", 1, "U(0, 1)", "misalignment angle (fraction)")
E_MASS = EPISODE.add("mass", 1, "U(-1, 1)", "mass dispersion")
E_INERTIA = EPISODE.add("inertia", 3, "U(-1, 1)", "inertia dispersion per body axis")
E_CP = EPISODE.add("cp_offset", 3, "U(-1, 1)", "centre-of-pressure dispersion per body axis")
E_CD = EPISODE.add("drag_coefficient", 1, "U(-1, 1)", "drag coefficient dispersion")
E_BIAS = EPISODE.add("bias", 12, "N(0, 1)", "navigation bias: position, velocity, attitude, rate")
EPISODE_SIZE = EPISODE.size

NOISE = L.Layout("Random numbers of one env's step, N(0, 1):")
N_NAV = NOISE.add("navigation", 12, "N(0, 1)", "navigation noise: position, velocity, "
                  "attitude, rate")
N_TORQUE = NOISE.add("torque", 3, "N(0, 1)", "torque noise per body axis")
NOISE_SIZE = NOISE.size
_N_TORQUE = N_TORQUE.start
_P, _V, _QR, _WR = L.P.start, L.V.start, L.Q_R.start, L.W_R.start


def enabled(config: EnvConfig) -> bool:
    """Whether any navigation, actuator or dispersion option of ``config`` is on."""
    return config.scenario.realistic


def spawn(generator: np.random.Generator) -> np.random.Generator:
    """A generator for these models from an env's generator, drawing nothing from it."""
    return np.random.Generator(np.random.PCG64(generator.bit_generator.seed_seq.spawn(1)[0]))


def draw_episode(rng: np.random.Generator) -> np.ndarray:
    """One env's episode numbers, (EPISODE_SIZE,) laid out as :data:`EPISODE`."""
    row = np.empty(EPISODE_SIZE)
    row[E_THRUST] = rng.uniform(-1.0, 1.0, 3)
    row[E_MIS_AXIS] = rng.normal(size=3)
    row[E_MIS_ANGLE] = rng.uniform(0.0, 1.0)
    row[E_MASS:E_CD + 1] = rng.uniform(-1.0, 1.0, 8)  # mass, inertia, cp offset, C_d at once
    row[E_BIAS] = rng.normal(size=12)
    return row


class Episode(NamedTuple):
    """The per-episode draws of n envs, in physical units.

    Attributes:
        draws: (n, EPISODE_SIZE) the random numbers (:data:`EPISODE`).
        model: (n, PARAM_SIZE) the true physics parameters (the dispersed follower).
        thrust: (n, 3) the thrust magnitude factors 1 + e per force axis.
        misalignment: (n, 3, 3) the force rotation R.
        bias: (n, 12) the navigation bias: position [m], velocity [m/s], attitude (rotation
            vector) [rad], rate [rad/s].
    """

    draws: np.ndarray
    model: np.ndarray
    thrust: np.ndarray
    misalignment: np.ndarray
    bias: np.ndarray


def _nav_sigmas(nav, bias: bool) -> np.ndarray:
    """The (12,) 1-sigmas [m, m/s, rad, rad/s] of the bias or of the noise."""
    if bias:
        s = (nav.position_bias, nav.velocity_bias, nav.attitude_bias_deg * _DEG,
             nav.rate_bias_deg * _DEG)
    else:
        s = (nav.position_noise, nav.velocity_noise, nav.attitude_noise_deg * _DEG,
             nav.rate_noise_deg * _DEG)
    return np.repeat(np.asarray(s, dtype=float), 3)


def _rotations(axis, angle):
    """(n, 3, 3) rotations by ``angle`` (n,) [rad] about ``axis`` (n, 3)."""
    u = axis / np.maximum(np.linalg.norm(axis, axis=1), 1e-300)[:, None]
    return frames.quat_to_dcm(frames.rotvec_to_quat(u * angle[:, None]))


def episode(draws, params: core.Params) -> Episode:
    """The :class:`Episode` of the numbers ``draws`` (n, EPISODE_SIZE) for ``params``."""
    sc = params.config.scenario
    act, disp = sc.actuators, sc.dispersion
    n = draws.shape[0]
    nominal = np.asarray(params.model).reshape(-1, L.PARAM_SIZE)[-1]
    model = np.tile(nominal, (n, 1))
    if not disp.perfect:
        model[:, L.M_F] *= 1.0 + disp.mass_pct / 100.0 * draws[:, E_MASS]
        d = np.sqrt(1.0 + disp.inertia_pct / 100.0 * draws[:, E_INERTIA])
        J = d[:, :, None] * nominal[L.J_F].reshape(3, 3) * d[:, None, :]
        model[:, L.J_F] = J.reshape(n, 9)
        model[:, L.JINV_F] = np.linalg.inv(J).reshape(n, 9)
        model[:, L.CP_F] += disp.cp_offset * draws[:, E_CP]
        model[:, L.CDA_F] *= 1.0 + disp.drag_coefficient_pct / 100.0 * draws[:, E_CD]
    thrust = 1.0 + act.thrust_error_pct / 100.0 * draws[:, E_THRUST]
    mis = _rotations(draws[:, E_MIS_AXIS], act.misalignment_deg * _DEG * draws[:, E_MIS_ANGLE])
    bias = draws[:, E_BIAS] * _nav_sigmas(sc.navigation, True)
    return Episode(draws, model, thrust, mis, bias)


def actuate(applied, episode: Episode, noise, params: core.Params):
    """``(command, U)``: the command (n, 6) in units of the limits after the pulse rounding,
    and the delivered input U (n, 6) [N, N m] (see the module docstring) of the applied
    command ``applied`` (n, 6) (the action clipped and mapped), with the step's ``noise``
    (n, NOISE_SIZE)."""
    act = params.config.scenario.actuators
    n = applied.shape[0]
    cmd, U = np.empty((n, 6)), np.empty((n, 6))
    per_step = params.dt / act.pulse_width if act.pulse_width > 0.0 else 0.0
    _actuate_rows(np.ascontiguousarray(applied, dtype=np.float64), params.action_scale,
                  episode.thrust, episode.misalignment, act.torque_noise,
                  np.ascontiguousarray(noise), per_step, math.floor(per_step + 1e-9), cmd, U)
    return cmd, U


@njit(cache=True)
def _actuate_rows(A, scale, thrust, R, torque_noise, noise, per_step, max_pulses, cmd, U):
    """:func:`actuate`'s rows (per_step = dt / pulse width, 0: no rounding)."""
    for i in range(A.shape[0]):
        f = np.empty(3)
        for j in range(3):
            a = A[i, j]
            if per_step > 0.0:
                a = math.copysign(min(np.rint(abs(a) * per_step), max_pulses) / per_step, a)
            cmd[i, j] = a
            f[j] = a * scale[j] * thrust[i, j]
        for j in range(3):
            U[i, j] = R[i, j, 0] * f[0] + R[i, j, 1] * f[1] + R[i, j, 2] * f[2]
            cmd[i, 3 + j] = A[i, 3 + j]
            U[i, 3 + j] = A[i, 3 + j] * scale[3 + j] + torque_noise * noise[i, _N_TORQUE + j]


def measure(x, bias, noise, params: core.Params) -> np.ndarray:
    """The measured states (n, 26) of the true states x (n, 26): relative position, velocity,
    attitude and rate with the episode's ``bias`` (n, 12) and the step's ``noise``
    (n, NOISE_SIZE) (the leader's part is the true one)."""
    err = bias + noise[:, N_NAV] * _nav_sigmas(params.config.scenario.navigation, False)
    m = np.array(x, dtype=np.float64)
    _measure_rows(m, err)
    return m


@njit(cache=True)
def _measure_rows(m, err):
    """:func:`measure` in place on the rows of m (err (n, 12) the errors [m, m/s, rad,
    rad/s]): q_r (x) q(err[6:9]), normalised (frames.rotvec_to_quat's quaternion)."""
    for i in range(m.shape[0]):
        for j in range(3):
            m[i, _P + j] += err[i, j]
            m[i, _V + j] += err[i, 3 + j]
            m[i, _WR + j] += err[i, 9 + j]
        r0, r1, r2 = err[i, 6], err[i, 7], err[i, 8]
        angle = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        k = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
        b0, b1, b2, b3 = math.cos(0.5 * angle), r0 * k, r1 * k, r2 * k
        a0, a1, a2, a3 = m[i, _QR], m[i, _QR + 1], m[i, _QR + 2], m[i, _QR + 3]
        e0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
        e1 = a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2
        e2 = a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1
        e3 = a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0
        nq = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)
        m[i, _QR], m[i, _QR + 1], m[i, _QR + 2], m[i, _QR + 3] = e0 / nq, e1 / nq, e2 / nq, e3 / nq
