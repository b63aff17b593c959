"""Typed, validated configuration of the Formation6DOF environment, and YAML scenario loading.

An :class:`EnvConfig` has four sections:

* :class:`ScenarioConfig` -- the physics: orbit (:class:`OrbitConfig`), the two spacecraft
  (:class:`SpacecraftConfig`), perturbations (:class:`PerturbationConfig`), actuators
  (:class:`ActuatorConfig`), leader mode and attitude, control step and RK4 substeps;
* :class:`TaskConfig` -- start distribution, target, episode-ending limits, success tolerances;
* :class:`RewardConfig` -- the guidance field and the reward weights;
* :class:`ObservationConfig` -- the observation's scales.

Every dataclass validates itself on construction: a bad value raises ``ValueError`` naming the
field by its full path (``task.keep_out_radius``), the value and the allowed range.

Scenario files live in ``configs/envs/<name>.yml`` at the repository root; a wheel carries the
same files as package data in ``formation_env/scenarios/`` (see :data:`SCENARIO_DIR`). A file
holds any subset of the sections; what it leaves out keeps the dataclass default, an unknown key
is an error. ``load_config("seed")`` loads a named scenario, ``load_config("path/to/file.yml")`` a
file; :meth:`EnvConfig.replace` applies keyword overrides the way ``gym.make`` does.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from formation_env import constants
from formation_env.dynamics.params import ModelParams, Perturbations, Spacecraft


def _scenario_dir() -> Path:
    """The packaged ``formation_env/scenarios`` (a wheel install) if present, else the
    repository's ``configs/envs`` (a source tree or an editable install)."""
    here = Path(__file__).resolve().parent
    packaged = here / "scenarios"
    return packaged if packaged.is_dir() else here.parent / "configs" / "envs"


#: Folder of the named scenarios: ``configs/envs`` at the repository root, the one copy that is
#: edited; a wheel carries it as ``formation_env/scenarios`` (pyproject.toml's package-dir).
SCENARIO_DIR = _scenario_dir()

LEADER_MODES = ("free", "controlled")
LEADER_ATTITUDES = ("lvlh", "inertial", "rigid")
FORCE_FRAMES = ("lvlh", "body")


# --- validation helpers -----------------------------------------------------------------------
def _number(path, value, lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False, unit=""):
    """Return ``value`` as a float, or raise ValueError naming ``path`` and the allowed range."""
    lo_b, hi_b = ("(" if lo_open else "["), (")" if hi_open else "]")
    rng = f"{lo_b}{lo:g}, {hi:g}{hi_b}{(' ' + unit) if unit else ''}"
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{path} must be a number in {rng}, got {value!r}")
    v = float(value)
    bad = (
        not math.isfinite(v)
        or (v <= lo if lo_open else v < lo)
        or (v >= hi if hi_open else v > hi)
    )
    if bad:
        raise ValueError(f"{path} must be in {rng}, got {value!r}")
    return v


def _integer(path, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{path} must be an integer in [{lo}, {hi}], got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{path} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def _boolean(path, value):
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{path} must be true or false, got {value!r}")
    return bool(value)


def _choice(path, value, allowed):
    if value not in allowed:
        raise ValueError(f"{path} must be one of {allowed}, got {value!r}")
    return value


def _vector(path, value, n, lo=-math.inf, hi=math.inf, unit=""):
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{path} must be {n} numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{path} must be {n} numbers, got {value!r}")
    for k, v in enumerate(arr):
        _number(f"{path}[{k}]", float(v), lo, hi, unit=unit)
    return tuple(float(v) for v in arr)


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


class _Section:
    """Shared behaviour of the config dataclasses: dict round trip with strict keys."""

    _path = ""

    @classmethod
    def from_dict(cls, data, path=None):
        """Build from a mapping; nested sections may be mappings too. Unknown keys are errors."""
        path = cls._path if path is None else path
        if isinstance(data, cls):
            return data
        if not isinstance(data, Mapping):
            raise ValueError(f"{path or 'config'} must be a mapping, got {data!r}")
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - set(names))
        if unknown:
            where = f"{path}." if path else ""
            raise ValueError(
                f"unknown configuration key(s) {[where + k for k in unknown]}; "
                f"allowed in {path or 'the top level'}: {sorted(names)}"
            )
        kwargs = {}
        for key, value in data.items():
            sub = _SECTION_TYPES.get((cls.__name__, key))
            if sub is not None:
                value = sub.from_dict(value, f"{path}.{key}" if path else key)
            kwargs[key] = value
        return cls(**kwargs)

    def to_dict(self):
        """A plain dict (tuples as lists) that :meth:`from_dict` turns back into ``self``."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, _Section):
                value = value.to_dict()
            elif isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[f.name] = value
        return out


# --- sections ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class OrbitConfig(_Section):
    """The leader's orbit (osculating elements at the start of an episode).

    Attributes:
        perigee_radius: r_p [m], > R_E + 100 km; the seed's 6621 km (6371 km + 250 km).
        eccentricity: e [-], in [0, 0.9].
        inclination_deg: i [deg], in [0, 180].
        raan_deg: right ascension of the ascending node [deg], in [-360, 360].
        argp_deg: argument of perigee [deg], in [-360, 360].
        true_anomaly_deg: (low, high) [deg]: the start true anomaly is drawn uniformly in
            [low, high) each episode (low == high fixes it); each in [-360, 720], low <= high.
    """

    _path = "scenario.orbit"
    perigee_radius: float = 6621e3
    eccentricity: float = 0.2
    inclination_deg: float = 10.0
    raan_deg: float = 0.0
    argp_deg: float = 0.0
    true_anomaly_deg: tuple = (0.0, 360.0)

    def __post_init__(self):
        p = self._path
        _set(
            self,
            "perigee_radius",
            _number(f"{p}.perigee_radius", self.perigee_radius,
                    constants.R_EARTH + 100e3, 1e9, unit="m"),
        )
        _set(self, "eccentricity", _number(f"{p}.eccentricity", self.eccentricity, 0.0, 0.9))
        _set(self, "inclination_deg",
             _number(f"{p}.inclination_deg", self.inclination_deg, 0.0, 180.0, unit="deg"))
        for name in ("raan_deg", "argp_deg"):
            _set(self, name, _number(f"{p}.{name}", getattr(self, name), -360.0, 360.0,
                                     unit="deg"))
        nu = _vector(f"{p}.true_anomaly_deg", self.true_anomaly_deg, 2, -360.0, 720.0, "deg")
        if nu[0] > nu[1]:
            raise ValueError(f"{p}.true_anomaly_deg must have low <= high, got {list(nu)}")
        _set(self, "true_anomaly_deg", nu)

    @property
    def semi_major_axis(self):
        """a = r_p / (1 - e) [m]."""
        return self.perigee_radius / (1.0 - self.eccentricity)


@dataclass(frozen=True)
class SpacecraftConfig(_Section):
    """One spacecraft (see :class:`formation_env.dynamics.params.Spacecraft`).

    Attributes:
        mass: [kg], in (0, 1e5].
        inertia: [kg m^2], 3 diagonal values or a 3x3 symmetric positive-definite matrix.
        drag_area: cross-section [m^2], in [0, 1e3].
        drag_coefficient: C_d [-], in [0, 10].
        cp_offset: centre of pressure from the centre of mass, body axes [m], each in [-10, 10].
    """

    _path = "scenario.spacecraft"
    mass: float = 100.0
    inertia: tuple = (0.06, 0.06, 0.003)
    drag_area: float = 1.0
    drag_coefficient: float = 2.2
    cp_offset: tuple = (0.0, 0.0, 0.0)
    name: str = field(default="spacecraft", compare=False, repr=False)

    def __post_init__(self):
        p = f"scenario.{self.name}"
        _set(self, "mass", _number(f"{p}.mass", self.mass, 0.0, 1e5, lo_open=True, unit="kg"))
        try:
            J = np.asarray(self.inertia, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"{p}.inertia must be 3 or 3x3 numbers, got {self.inertia!r}"
            ) from None
        if J.shape == (3,):
            for k in range(3):
                _number(f"{p}.inertia[{k}]", float(J[k]), 0.0, 1e6, lo_open=True, unit="kg m^2")
            _set(self, "inertia", tuple(float(v) for v in J))
        elif J.shape == (3, 3) and np.all(np.isfinite(J)):
            if not np.allclose(J, J.T, rtol=0.0, atol=1e-12 * np.abs(J).max()):
                raise ValueError(f"{p}.inertia must be symmetric, got {J.tolist()}")
            if np.linalg.eigvalsh(J).min() <= 0.0:
                raise ValueError(f"{p}.inertia must be positive definite, got {J.tolist()}")
            _set(self, "inertia", tuple(tuple(float(v) for v in row) for row in J))
        else:
            raise ValueError(f"{p}.inertia must be 3 or 3x3 finite numbers, got {self.inertia!r}")
        _set(self, "drag_area",
             _number(f"{p}.drag_area", self.drag_area, 0.0, 1e3, unit="m^2"))
        _set(self, "drag_coefficient",
             _number(f"{p}.drag_coefficient", self.drag_coefficient, 0.0, 10.0))
        _set(self, "cp_offset", _vector(f"{p}.cp_offset", self.cp_offset, 3, -10.0, 10.0, "m"))

    def to_model(self, name):
        """The physics core's :class:`~formation_env.dynamics.params.Spacecraft`."""
        return Spacecraft(
            mass=self.mass,
            inertia=self.inertia,
            drag_area=self.drag_area,
            drag_coefficient=self.drag_coefficient,
            cp_offset=self.cp_offset,
            name=name,
        )

    def to_dict(self):
        out = super().to_dict()
        out.pop("name")
        return out


@dataclass(frozen=True)
class PerturbationConfig(_Section):
    """Perturbation switches. Forces act on both spacecraft in the ``free`` leader mode and on the
    follower alone (in full) in the ``controlled`` mode."""

    _path = "scenario.perturbations"
    j2: bool = True
    drag: bool = True
    gravity_gradient: bool = True
    drag_torque: bool = False

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _set(self, f.name, _boolean(f"{self._path}.{f.name}", getattr(self, f.name)))


@dataclass(frozen=True)
class ActuatorConfig(_Section):
    """The follower's actuators (zero-order hold over the control step).

    Attributes:
        max_force: thrust limit per axis [N], in (0, 1e3]; action 1 maps to it.
        max_torque: torque limit per axis [N m], in (0, 10].
        force_frame: axes of the force: ``"lvlh"`` (the leader's LVLH axes) or ``"body"``
            (the follower's body axes).
        action_exponent: the action map, ``u = limit * sign(a) |a|^k`` per axis, k in [1, 5]:
            1 is linear; 3 (cubic) gives fine resolution near zero (a = 0.37 is 5 % of the limit)
            with the full authority kept at a = 1.
    """

    _path = "scenario.actuators"
    max_force: float = 0.5
    max_torque: float = 1e-4
    force_frame: str = "lvlh"
    action_exponent: float = 1.0

    def __post_init__(self):
        p = self._path
        _set(self, "max_force",
             _number(f"{p}.max_force", self.max_force, 0.0, 1e3, lo_open=True, unit="N"))
        _set(self, "max_torque",
             _number(f"{p}.max_torque", self.max_torque, 0.0, 10.0, lo_open=True, unit="N m"))
        _choice(f"{p}.force_frame", self.force_frame, FORCE_FRAMES)
        _set(self, "action_exponent",
             _number(f"{p}.action_exponent", self.action_exponent, 1.0, 5.0))


@dataclass(frozen=True)
class ScenarioConfig(_Section):
    """The physics of the formation.

    Attributes:
        orbit, leader, follower, perturbations, actuators: sub-sections.
        leader_mode: ``"free"`` (both spacecraft perturbed; the default) or ``"controlled"``
            (the seed's leader, kept Keplerian by its own control; the follower feels its full
            perturbations).
        leader_attitude: ``"lvlh"`` (held on LVLH; default), ``"inertial"`` (held fixed in ECI)
            or ``"rigid"`` (torque-driven rigid body); the non-LVLH modes start aligned with LVLH
            (``"rigid"`` with LVLH's angular velocity).
        dt: control step [s], in (0, 60]; the action is held over it.
        substeps: RK4 substeps per control step, integer in [1, 100].
    """

    _path = "scenario"
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    leader: SpacecraftConfig = field(default_factory=lambda: SpacecraftConfig(name="leader"))
    follower: SpacecraftConfig = field(default_factory=lambda: SpacecraftConfig(name="follower"))
    perturbations: PerturbationConfig = field(default_factory=PerturbationConfig)
    actuators: ActuatorConfig = field(default_factory=ActuatorConfig)
    leader_mode: str = "free"
    leader_attitude: str = "lvlh"
    dt: float = 1.0
    substeps: int = 2

    def __post_init__(self):
        p = self._path
        for name, cls in (("orbit", OrbitConfig), ("perturbations", PerturbationConfig),
                          ("actuators", ActuatorConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{p}.{name} must be a {cls.__name__}, got "
                                 f"{getattr(self, name)!r}")
        for name in ("leader", "follower"):
            sc = getattr(self, name)
            if not isinstance(sc, SpacecraftConfig):
                raise ValueError(f"{p}.{name} must be a SpacecraftConfig, got {sc!r}")
            if sc.name != name:
                _set(self, name, dataclasses.replace(sc, name=name))
        _choice(f"{p}.leader_mode", self.leader_mode, LEADER_MODES)
        _choice(f"{p}.leader_attitude", self.leader_attitude, LEADER_ATTITUDES)
        _set(self, "dt", _number(f"{p}.dt", self.dt, 0.0, 60.0, lo_open=True, unit="s"))
        _set(self, "substeps", _integer(f"{p}.substeps", self.substeps, 1, 100))

    def model_params(self):
        """The physics core's :class:`~formation_env.dynamics.params.ModelParams`."""
        pert = self.perturbations
        return ModelParams(
            leader=self.leader.to_model("leader"),
            follower=self.follower.to_model("follower"),
            perturbations=Perturbations(
                j2=pert.j2,
                drag=pert.drag,
                gravity_gradient=pert.gravity_gradient,
                drag_torque=pert.drag_torque,
            ),
            leader_mode=self.leader_mode,
            leader_attitude=self.leader_attitude,
            force_frame=self.actuators.force_frame,
        )


@dataclass(frozen=True)
class TaskConfig(_Section):
    """Start distribution, target, episode end and success.

    Noise is uniform per axis in [-half-width, +half-width]; the start attitude is the nominal
    one times a rotation with a uniform rotation vector (each component within the half-width).

    Attributes:
        start_position: nominal start p [m], LVLH (the seed's 10 m behind along-track).
        start_position_noise: half-width per axis [m], in [0, 100].
        start_velocity_noise: half-width per axis [m/s] around the co-moving velocity, [0, 1].
        start_attitude_noise_deg: half-width per rotation-vector axis [deg], in [0, 180].
        start_rate_noise_deg: half-width per axis of w_r [deg/s], in [0, 30].
        target_position: p_d [m], LVLH (the seed's [100, 70, 50]).
        target_quaternion: q_d, follower body relative to leader body, scalar first (unit).
        randomize_target: draw a target each episode (then it is in the observation).
        target_position_range: half-width per axis around ``target_position`` [m], [0, 1000].
        target_attitude_range_deg: the random target attitude is ``target_quaternion`` times a
            rotation of angle uniform in [0, range] about a uniformly random axis [deg], [0, 180].
        keep_out_radius: collision sphere around the leader [m], in (0, 1000].
        escape_radius: episode ends farther than this from the target [m], in (0, 1e5].
        max_rate: tumbling limit on |w_r| [rad/s], in (0, 10].
        success_position, success_velocity: tolerances [m], [m/s], > 0.
        success_attitude_deg, success_rate_deg: tolerances [deg], [deg/s], > 0.
        success_hold_time: the tolerances must hold this long [s], in [0, 1e6].
        max_episode_steps: the time limit [steps of ``dt``], an integer in [1, 1e9]: the episode
            is truncated after this many steps (every adapter reads it).
    """

    _path = "task"
    start_position: tuple = (0.0, -10.0, 0.0)
    start_position_noise: float = 1.0
    start_velocity_noise: float = 0.01
    start_attitude_noise_deg: float = 5.0
    start_rate_noise_deg: float = 0.3
    target_position: tuple = (100.0, 70.0, 50.0)
    target_quaternion: tuple = (0.0, 1.0, 0.0, 0.0)
    randomize_target: bool = False
    target_position_range: float = 50.0
    target_attitude_range_deg: float = 180.0
    keep_out_radius: float = 2.0
    escape_radius: float = 1000.0
    max_rate: float = 1.0
    success_position: float = 1.0
    success_velocity: float = 0.01
    success_attitude_deg: float = 1.0
    success_rate_deg: float = 0.1
    success_hold_time: float = 300.0
    max_episode_steps: int = 2000

    def __post_init__(self):
        p = self._path
        _set(self, "max_episode_steps",
             _integer(f"{p}.max_episode_steps", self.max_episode_steps, 1, 10**9))
        _set(self, "start_position",
             _vector(f"{p}.start_position", self.start_position, 3, -1e5, 1e5, "m"))
        for name, hi, unit in (
            ("start_position_noise", 100.0, "m"),
            ("start_velocity_noise", 1.0, "m/s"),
            ("start_attitude_noise_deg", 180.0, "deg"),
            ("start_rate_noise_deg", 30.0, "deg/s"),
            ("target_position_range", 1000.0, "m"),
            ("target_attitude_range_deg", 180.0, "deg"),
            ("success_hold_time", 1e6, "s"),
        ):
            _set(self, name, _number(f"{p}.{name}", getattr(self, name), 0.0, hi, unit=unit))
        _set(self, "target_position",
             _vector(f"{p}.target_position", self.target_position, 3, -1e5, 1e5, "m"))
        q = _vector(f"{p}.target_quaternion", self.target_quaternion, 4, -1.0, 1.0)
        if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-6:
            raise ValueError(f"{p}.target_quaternion must be a unit quaternion (scalar first), "
                             f"got {list(q)}")
        _set(self, "target_quaternion", q)
        _set(self, "randomize_target", _boolean(f"{p}.randomize_target", self.randomize_target))
        for name, hi, unit in (
            ("keep_out_radius", 1000.0, "m"),
            ("escape_radius", 1e5, "m"),
            ("max_rate", 10.0, "rad/s"),
            ("success_position", 1e5, "m"),
            ("success_velocity", 100.0, "m/s"),
            ("success_attitude_deg", 180.0, "deg"),
            ("success_rate_deg", 1e4, "deg/s"),
        ):
            _set(self, name, _number(f"{p}.{name}", getattr(self, name), 0.0, hi,
                                     lo_open=True, unit=unit))
        self._check_geometry()

    def _check_geometry(self):
        """The start must not already end the episode, whatever the noise draws."""
        p = self._path
        p0 = np.asarray(self.start_position)
        spread = math.sqrt(3.0) * self.start_position_noise
        closest = float(np.linalg.norm(p0)) - spread
        if closest <= self.keep_out_radius:
            raise ValueError(
                f"{p}.start_position {list(p0)} with noise {self.start_position_noise} m can start "
                f"within {closest:.3g} m of the leader, inside task.keep_out_radius = "
                f"{self.keep_out_radius} m"
            )
        pd = np.asarray(self.target_position)
        t_spread = math.sqrt(3.0) * self.target_position_range if self.randomize_target else 0.0
        if float(np.linalg.norm(pd)) - t_spread <= self.keep_out_radius:
            raise ValueError(
                f"{p}.target_position {list(pd)} (range {t_spread / math.sqrt(3):g} m) can lie "
                f"inside task.keep_out_radius = {self.keep_out_radius} m"
            )
        farthest = float(np.linalg.norm(pd - p0)) + spread + t_spread
        if farthest >= self.escape_radius:
            raise ValueError(
                f"task.escape_radius = {self.escape_radius} m must exceed the largest start "
                f"distance to the target, {farthest:.4g} m"
            )


@dataclass(frozen=True)
class RewardConfig(_Section):
    """Guidance field and reward weights (see the environment's docstring, "Rewards").

    Guidance (the shaping that worked in calibration: linear, uncapped terms rewarding the match
    to a guidance field): commanded velocity v_c = -sat(k_p e_p, v_max) and rate
    w_c = -sat(k_q phi, w_max), sat() limiting the norm.

    Attributes:
        guidance_position_gain: k_p [1/s], in (0, 10].
        guidance_max_speed: v_max [m/s], in (0, 10].
        guidance_attitude_gain: k_q [1/s], in (0, 10].
        guidance_max_rate: w_max [rad/s], in (0, 1].
        position_weight, position_scale: -w |e_p| / scale ([m]).
        attitude_weight: -w theta / pi.
        velocity_weight, velocity_scale: -w |v - v_c| / scale ([m/s]).
        rate_weight, rate_scale: -w |w_r - w_c| / scale ([rad/s]).
        position_kernel_weights, position_kernel_scales: sum_k w_k exp(-|e_p| / s_k) ([m]).
        attitude_kernel_weights, attitude_kernel_scales_deg: sum_k w_k exp(-theta / s_k) ([deg]).
        force_weight: -w |a_F| (a_F: the force part of the clipped action, Euclidean norm).
        torque_weight: -w |a_T|.
        terminal_gamma: gamma in the terminal reward (min(r, 0) - r_max) / (1 - gamma),
            in [0, 0.9999]; use at least the agent's discount factor.
    """

    _path = "reward"
    guidance_position_gain: float = 0.04
    guidance_max_speed: float = 0.3
    guidance_attitude_gain: float = 0.08
    guidance_max_rate: float = 0.03
    position_weight: float = 0.1
    position_scale: float = 100.0
    attitude_weight: float = 0.1
    velocity_weight: float = 1.0
    velocity_scale: float = 0.3
    rate_weight: float = 1.0
    rate_scale: float = 0.03
    position_kernel_weights: tuple = (0.5, 0.5)
    position_kernel_scales: tuple = (1.0, 0.1)
    attitude_kernel_weights: tuple = (0.5, 0.5)
    attitude_kernel_scales_deg: tuple = (1.0, 0.1)
    force_weight: float = 0.05
    torque_weight: float = 0.01
    terminal_gamma: float = 0.99

    def __post_init__(self):
        p = self._path
        for name, hi, unit in (
            ("guidance_position_gain", 10.0, "1/s"),
            ("guidance_max_speed", 10.0, "m/s"),
            ("guidance_attitude_gain", 10.0, "1/s"),
            ("guidance_max_rate", 1.0, "rad/s"),
            ("position_scale", 1e5, "m"),
            ("velocity_scale", 100.0, "m/s"),
            ("rate_scale", 10.0, "rad/s"),
        ):
            _set(self, name, _number(f"{p}.{name}", getattr(self, name), 0.0, hi,
                                     lo_open=True, unit=unit))
        for name in ("position_weight", "attitude_weight", "velocity_weight", "rate_weight",
                     "force_weight", "torque_weight"):
            _set(self, name, _number(f"{p}.{name}", getattr(self, name), 0.0, 1e3))
        for name, lo, lo_open, unit in (
            ("position_kernel_weights", 0.0, False, ""),
            ("position_kernel_scales", 0.0, True, "m"),
            ("attitude_kernel_weights", 0.0, False, ""),
            ("attitude_kernel_scales_deg", 0.0, True, "deg"),
        ):
            v = _vector(f"{p}.{name}", getattr(self, name), 2, lo, 1e5, unit)
            for k, x in enumerate(v):
                _number(f"{p}.{name}[{k}]", x, lo, 1e5, lo_open=lo_open, unit=unit)
            _set(self, name, v)
        _set(self, "terminal_gamma",
             _number(f"{p}.terminal_gamma", self.terminal_gamma, 0.0, 0.9999))

    @property
    def max_reward(self):
        """The largest per-step reward (all kernels at their peak, every penalty zero)."""
        return sum(self.position_kernel_weights) + sum(self.attitude_kernel_weights)


@dataclass(frozen=True)
class ObservationConfig(_Section):
    """Scales of the observation (see the environment's docstring, "Observation Space").

    Attributes:
        position_scale [m], velocity_scale [m/s], rate_scale [rad/s]: coarse features are the
            quantity divided by its scale, clipped to +-``clip``.
        fine_position [m], fine_velocity [m/s], fine_angle [rad], fine_rate [rad/s]: fine
            features are tanh(quantity / scale).
        target_scale: the randomised target position is observed as p_d / target_scale [m].
        clip: bound of the coarse features, in [1, 1e4].
    """

    _path = "observation"
    position_scale: float = 100.0
    velocity_scale: float = 0.3
    rate_scale: float = 0.1
    fine_position: float = 3.0
    fine_velocity: float = 0.03
    fine_angle: float = 0.05
    fine_rate: float = 0.003
    target_scale: float = 100.0
    clip: float = 10.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            lo, lo_open = (1.0, False) if f.name == "clip" else (0.0, True)
            hi = 1e4 if f.name == "clip" else 1e6
            _set(self, f.name, _number(f"{self._path}.{f.name}", getattr(self, f.name), lo, hi,
                                       lo_open=lo_open))


_SECTION_TYPES = {
    ("ScenarioConfig", "orbit"): OrbitConfig,
    ("ScenarioConfig", "perturbations"): PerturbationConfig,
    ("ScenarioConfig", "actuators"): ActuatorConfig,
    ("EnvConfig", "scenario"): ScenarioConfig,
    ("EnvConfig", "task"): TaskConfig,
    ("EnvConfig", "reward"): RewardConfig,
    ("EnvConfig", "observation"): ObservationConfig,
}


class _SpacecraftSection:
    """from_dict for the leader / follower fields (they carry their name)."""

    def __init__(self, name):
        self.name = name

    def from_dict(self, data, path):
        if isinstance(data, SpacecraftConfig):
            return dataclasses.replace(data, name=self.name)
        if not isinstance(data, Mapping):
            raise ValueError(f"{path} must be a mapping, got {data!r}")
        allowed = [f.name for f in dataclasses.fields(SpacecraftConfig) if f.name != "name"]
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ValueError(f"unknown configuration key(s) {[f'{path}.{k}' for k in unknown]}; "
                             f"allowed in {path}: {sorted(allowed)}")
        return SpacecraftConfig(**data, name=self.name)


_SECTION_TYPES[("ScenarioConfig", "leader")] = _SpacecraftSection("leader")
_SECTION_TYPES[("ScenarioConfig", "follower")] = _SpacecraftSection("follower")


@dataclass(frozen=True)
class EnvConfig(_Section):
    """The whole environment configuration.

    Attributes:
        scenario, task, reward, observation: the sections.
        name: a label (the scenario file's name when loaded from one).
        description: free text.
    """

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    name: str = "default"
    description: str = ""

    def __post_init__(self):
        for name, cls in (("scenario", ScenarioConfig), ("task", TaskConfig),
                          ("reward", RewardConfig), ("observation", ObservationConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__} or a mapping, got "
                                 f"{getattr(self, name)!r}")
        if not isinstance(self.name, str) or not isinstance(self.description, str):
            raise ValueError("name and description must be strings")

    def replace(self, **overrides):
        """A copy with overrides merged in, the way ``gym.make`` keyword arguments are.

        Keys are :class:`ScenarioConfig` fields (``orbit``, ``leader``, ``follower``,
        ``perturbations``, ``actuators``, ``leader_mode``, ``leader_attitude``, ``dt``,
        ``substeps``) and the sections ``task``, ``reward``, ``observation``. Section values are
        mappings merged key by key into the current values (or dataclass instances that replace
        them).
        """
        if not overrides:
            return self
        data = self.to_dict()
        scenario_keys = {f.name for f in dataclasses.fields(ScenarioConfig)}
        top_keys = {"task", "reward", "observation", "name", "description"}
        for key, value in overrides.items():
            if isinstance(value, _Section):
                value = value.to_dict()
            if key in scenario_keys:
                data["scenario"][key] = _merge(data["scenario"][key], value)
            elif key in top_keys:
                data[key] = _merge(data[key], value)
            else:
                raise ValueError(
                    f"unknown argument {key!r} for Formation6DOF-v0; allowed: "
                    f"{sorted(scenario_keys | top_keys | {'scenario', 'render_mode'})}"
                )
        return EnvConfig.from_dict(data)


def _merge(base, new):
    if isinstance(base, dict) and isinstance(new, Mapping):
        out = dict(base)
        for k, v in new.items():
            out[k] = _merge(base[k], v) if k in base else v
        return out
    return new


# --- scenario files ---------------------------------------------------------------------------
def available_scenarios():
    """Names of the scenario files in :data:`SCENARIO_DIR` (sorted)."""
    if not SCENARIO_DIR.is_dir():
        return ["default"]
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yml"))


def load_config(scenario: str | os.PathLike | Mapping | EnvConfig = "default") -> EnvConfig:
    """An :class:`EnvConfig` from a scenario name, a YAML path, a mapping or an EnvConfig.

    A name is looked up as ``<name>.yml`` in :data:`SCENARIO_DIR` (``configs/envs``, or the
    wheel's ``formation_env/scenarios``); ``"default"`` falls back to the dataclass defaults
    when the file is absent.
    """
    if isinstance(scenario, EnvConfig):
        return scenario
    if isinstance(scenario, Mapping):
        return EnvConfig.from_dict(scenario)
    if not isinstance(scenario, str | os.PathLike):
        raise ValueError(f"scenario must be a name, a path, a mapping or an EnvConfig, "
                         f"got {scenario!r}")
    text = os.fspath(scenario)
    is_path = text.endswith((".yml", ".yaml")) or os.sep in text or "/" in text
    path = Path(text) if is_path else SCENARIO_DIR / f"{text}.yml"
    if not path.is_file():
        if not is_path and text == "default":
            return EnvConfig()
        if is_path:
            raise ValueError(f"scenario file {text!r} does not exist")
        raise ValueError(f"unknown scenario {text!r}; available: {available_scenarios()} "
                         f"(files in {SCENARIO_DIR}) or a path to a .yml file")
    import yaml

    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, Mapping):
        raise ValueError(f"scenario file {path} must hold a mapping, got {type(data).__name__}")
    data = dict(data)
    data.setdefault("name", path.stem)
    try:
        return EnvConfig.from_dict(data)
    except ValueError as err:
        raise ValueError(f"{path.name}: {err}") from None


def make_config(scenario="default", **overrides) -> EnvConfig:
    """:func:`load_config` then :meth:`EnvConfig.replace` -- what ``gym.make`` kwargs do."""
    return load_config(scenario).replace(**overrides)
