"""The sections of the environment's configuration (:class:`formation_env.config.EnvConfig`):
the physics (:class:`ScenarioConfig` and its orbit, actuators, navigation and dispersion), the
task (:class:`TaskConfig`), the reward (:class:`RewardConfig`) and the observation's scales
(:class:`ObservationConfig`), each field declared once with :mod:`formation_env.schema`
(default, range, unit, meaning) and each section's own cross-field checks.

Kept apart from :mod:`formation_env.config`, which assembles them into :class:`EnvConfig`,
loads the scenario files and writes docs/config.md, and re-exports every name here (import
them from there).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from formation_env import constants, schema
from formation_env.dynamics import layout as L
from formation_env.dynamics.params import (
    ModelParams,
    Perturbations,
    Spacecraft,
    force_frame_field,
    leader_attitude_field,
    leader_mode_field,
    rigid_body_problem,
)
from formation_env.schema import FieldError, Section

#: The allowed modes (one definition each: :mod:`formation_env.dynamics.layout`).
LEADER_MODES, LEADER_ATTITUDES, FORCE_FRAMES = L.LEADER_MODES, L.LEADER_ATTITUDES, L.FORCE_FRAMES


def _noise(default, hi, unit, doc):
    return schema.number(default, 0.0, hi, unit=unit, doc=doc)


def _positive(default, hi, unit="", doc=""):
    return schema.number(default, 0.0, hi, lo_open=True, unit=unit, doc=doc)


@schema.section
class OrbitConfig(Section):
    """The leader's orbit (osculating elements at the start of an episode). The start true
    anomaly is drawn uniformly in [low, high) each episode (low == high fixes it)."""

    _path = "scenario.orbit"
    perigee_radius: float = schema.number(
        6621e3, constants.R_EARTH + 100e3, 1e9, unit="m", doc="r_p (the seed's 6371 + 250 km)")
    eccentricity: float = schema.number(0.2, 0.0, 0.9, doc="e")
    inclination_deg: float = schema.number(10.0, 0.0, 180.0, unit="deg", doc="i")
    raan_deg: float = schema.number(0.0, -360.0, 360.0, unit="deg",
                                    doc="right ascension of the ascending node")
    argp_deg: float = schema.number(0.0, -360.0, 360.0, unit="deg", doc="argument of perigee")
    true_anomaly_deg: tuple = schema.vector((0.0, 360.0), 2, -360.0, 720.0, unit="deg",
                                            doc="(low, high) of the start true anomaly")

    def _check(self):
        nu = self.true_anomaly_deg
        if nu[0] > nu[1]:
            raise FieldError("true_anomaly_deg", f"must have low <= high, got {list(nu)}")

    @property
    def semi_major_axis(self):
        """a = r_p / (1 - e) [m]."""
        return self.perigee_radius / (1.0 - self.eccentricity)


@schema.section
class ActuatorConfig(Section):
    """The follower's actuators (zero-order hold over the control step). The action map is
    ``u = limit * sign(a) |a|^k`` per axis: k = 1 is linear; 3 (cubic) gives fine resolution
    near zero (a = 0.37 is 5 % of the limit) with the full authority kept at a = 1."""

    _path = "scenario.actuators"
    max_force: float = schema.number(0.5, 0.0, 1e3, lo_open=True, unit="N",
                                     doc="thrust limit per axis (action 1)")
    max_torque: float = schema.number(1e-4, 0.0, 10.0, lo_open=True, unit="N m",
                                      doc="torque limit per axis")
    force_frame: str = force_frame_field()
    action_exponent: float = schema.number(1.0, 1.0, 5.0, doc="k of the action map")
    thrust_error_pct: float = schema.number(
        0.0, 0.0, 50.0, unit="%",
        doc="per-episode thrust magnitude error: each force axis delivers (1 + e) times its "
            "command, e ~ U(-x, x) / 100 (0: exact)")
    misalignment_deg: float = schema.number(
        0.0, 0.0, 10.0, unit="deg",
        doc="per-episode thruster misalignment: the force is rotated by an angle ~ U(0, x) "
            "about a uniformly random axis (0: aligned)")
    torque_noise: float = schema.number(
        0.0, 0.0, 10.0, unit="N m",
        doc="1-sigma per axis of a white torque noise added to the commanded torque, held "
            "over the step (0: none)")
    pulse_width: float = schema.number(
        0.0, 0.0, 60.0, unit="s",
        doc="on-off thrusters: the on-time |a_F| dt of each force axis is rounded to a "
            "multiple of this pulse width (minimum impulse bit max_force x pulse_width; "
            "0: continuous throttling)")

    @property
    def perfect(self):
        """True when the actuators deliver exactly the command (the default)."""
        return (self.thrust_error_pct == 0.0 and self.misalignment_deg == 0.0
                and self.torque_noise == 0.0 and self.pulse_width == 0.0)


@schema.section
class NavigationConfig(Section):
    """What the follower knows of its relative state (the observation; the reward and the success
    use the true state). Each measured quantity is the true one plus a per-episode bias (drawn
    at the reset, normal with the given 1-sigma per axis) plus a white noise (normal, drawn
    every step): p and v in LVLH axes, w_r in body axes, the attitude as q_r times a small
    rotation (bias + noise as a rotation vector, body axes). All zero (the default): perfect
    knowledge. The ``realistic`` scenario's values are those of a carrier-phase differential
    GPS receiver pair, star trackers and gyros (see the scenario file for the sources)."""

    _path = "scenario.navigation"
    position_noise: float = _noise(0.0, 100.0, "m", "1-sigma per axis of the position noise")
    velocity_noise: float = _noise(0.0, 10.0, "m/s", "1-sigma per axis of the velocity noise")
    attitude_noise_deg: float = _noise(0.0, 10.0, "deg",
                                       "1-sigma per axis of the attitude noise (rotation vector)")
    rate_noise_deg: float = _noise(0.0, 10.0, "deg/s", "1-sigma per axis of the rate noise")
    position_bias: float = _noise(0.0, 100.0, "m", "1-sigma per axis of the per-episode bias")
    velocity_bias: float = _noise(0.0, 10.0, "m/s", "1-sigma per axis of the per-episode bias")
    attitude_bias_deg: float = _noise(0.0, 10.0, "deg",
                                      "1-sigma per axis of the per-episode bias")
    rate_bias_deg: float = _noise(0.0, 10.0, "deg/s", "1-sigma per axis of the per-episode bias")
    delay: bool = schema.flag(
        False, doc="one-step delay: the observation at step k is the measurement made at step "
                   "k - 1 (at the reset, that of the start state)")

    @property
    def perfect(self):
        """True when the observation is computed from the true state (the default)."""
        return not self.delay and all(
            getattr(self, f.name) == 0.0 for f in self.schema_fields() if f.name != "delay")


@schema.section
class DispersionConfig(Section):
    """Per-episode draws of the follower's true physical parameters around the nominal values
    of ``scenario.follower`` (uniform, drawn at each reset). The dynamics use the drawn values;
    the nominal ones stay the model the env publishes to controllers (``plant.packed_model``).
    All zero (the default): the follower is exactly the nominal one."""

    _path = "scenario.dispersion"
    mass_pct: float = _noise(0.0, 50.0, "%", "mass m (1 + U(-x, x) / 100)")
    inertia_pct: float = _noise(
        0.0, 50.0, "%", "inertia D J D, D = diag(sqrt(1 + U(-x, x) / 100)) (each principal "
                        "moment of a diagonal J scaled by its own factor)")
    cp_offset: float = _noise(0.0, 1.0, "m", "centre of pressure + U(-x, x) per body axis")
    drag_coefficient_pct: float = _noise(0.0, 90.0, "%", "C_d (1 + U(-x, x) / 100)")

    @property
    def perfect(self):
        """True when the follower is the nominal one (the default)."""
        return all(getattr(self, f.name) == 0.0 for f in self.schema_fields())


@schema.section
class ScenarioConfig(Section):
    """The physics of the formation."""

    _path = "scenario"
    orbit: OrbitConfig = schema.subsection(OrbitConfig, doc="the leader's orbit")
    leader: Spacecraft = schema.subsection(lambda: Spacecraft(name="leader"), doc="the leader")
    follower: Spacecraft = schema.subsection(lambda: Spacecraft(name="follower"),
                                             doc="the follower")
    perturbations: Perturbations = schema.subsection(Perturbations, doc="switches")
    actuators: ActuatorConfig = schema.subsection(ActuatorConfig, doc="the follower's actuators")
    navigation: NavigationConfig = schema.subsection(
        NavigationConfig, doc="the follower's relative navigation (what the observation knows)")
    dispersion: DispersionConfig = schema.subsection(
        DispersionConfig, doc="per-episode draws of the follower's true mass, inertia, centre "
                              "of pressure and drag coefficient")
    leader_mode: str = leader_mode_field()
    leader_attitude: str = leader_attitude_field()
    dt: float = schema.number(1.0, 0.0, 60.0, lo_open=True, unit="s",
                              doc="control step (the action is held over it)")
    substeps: int = schema.integer(2, 1, 100, doc="RK4 substeps per control step")

    def _check(self):
        for which in ("leader", "follower"):
            problem = rigid_body_problem(getattr(self, which).inertia_matrix)
            if problem is not None:  # a warning: such a body integrates all the same
                warnings.warn(f"scenario.{which}.inertia is not a rigid body's: {problem}",
                              UserWarning, stacklevel=2)
        if self.actuators.pulse_width > self.dt:
            raise FieldError("actuators.pulse_width",
                             f"must not exceed the control step dt = {self.dt:g} s "
                             f"(in [0, {self.dt:g}] s), got {self.actuators.pulse_width!r}")

    @property
    def realistic(self):
        """True when any navigation, actuator or dispersion option is on (the env then steps
        through :mod:`formation_env.realism`)."""
        return not (self.navigation.perfect and self.actuators.perfect
                    and self.dispersion.perfect)

    def model_params(self):
        """The physics core's :class:`~formation_env.dynamics.params.ModelParams`."""
        return ModelParams(
            leader=self.leader,
            follower=self.follower,
            perturbations=self.perturbations,
            leader_mode=self.leader_mode,
            leader_attitude=self.leader_attitude,
            force_frame=self.actuators.force_frame,
        )


@schema.section
class TaskConfig(Section):
    """Start distribution, target, episode end and success.

    Noise is uniform per axis in [-half-width, +half-width]; the start attitude is the nominal
    one times a rotation with a uniform rotation vector (each component within the half-width).
    The random target (``randomize_target``) is drawn from ``target_distribution``: ``box``
    (the default) is ``target_position`` plus uniform noise per axis within
    ``target_position_range`` and ``target_quaternion`` times a rotation of angle uniform in
    [0, ``target_attitude_range_deg``] about a uniformly random axis; ``shell`` (the goal env's)
    is a position uniform in the volume of the spherical shell ``target_radius_range`` around
    the leader and an attitude uniform on SO(3) (``target_position``, ``target_quaternion`` and
    the two ranges of ``box`` are not used).
    """

    _path = "task"
    start_position: tuple = schema.vector(
        (0.0, -10.0, 0.0), 3, -1e5, 1e5, unit="m",
        doc="nominal start p, LVLH (the seed's 10 m behind along-track)")
    start_position_noise: float = _noise(1.0, 100.0, "m", "half-width per axis")
    start_velocity_noise: float = _noise(0.01, 1.0, "m/s",
                                         "half-width per axis around the co-moving velocity")
    start_attitude_noise_deg: float = _noise(5.0, 180.0, "deg",
                                             "half-width per rotation-vector axis")
    start_rate_noise_deg: float = _noise(0.3, 30.0, "deg/s", "half-width per axis of w_r")
    target_position: tuple = schema.vector((100.0, 70.0, 50.0), 3, -1e5, 1e5, unit="m",
                                           doc="p_d, LVLH (the seed's)")
    target_quaternion: tuple = schema.vector(
        (0.0, 1.0, 0.0, 0.0), 4, -1.0, 1.0,
        doc="q_d, follower body relative to leader body, scalar first (unit)")
    randomize_target: bool = schema.flag(
        False, doc="draw a target each episode (then it is in the observation)")
    target_position_range: float = _noise(50.0, 1000.0, "m",
                                          "half-width per axis around target_position")
    target_attitude_range_deg: float = _noise(180.0, 180.0, "deg",
                                              "largest random target rotation")
    target_distribution: str = schema.choice(
        "box", ("box", "shell"),
        doc="the random target's distribution: box (around target_position) or shell (around "
            "the leader, any attitude)")
    target_radius_range: tuple = schema.vector(
        (20.0, 200.0), 2, 0.0, 1e5, unit="m",
        doc="shell: inner and outer radius of the random target position around the leader")
    keep_out_radius: float = _positive(2.0, 1000.0, "m", "collision sphere around the leader")
    escape_radius: float = _positive(1000.0, 1e5, "m",
                                     "the episode ends farther than this from the target")
    max_rate: float = _positive(1.0, 10.0, "rad/s", "tumbling limit on |w_r|")
    success_position: float = _positive(1.0, 1e5, "m", "success tolerance")
    success_velocity: float = _positive(0.01, 100.0, "m/s", "success tolerance")
    success_attitude_deg: float = _positive(1.0, 180.0, "deg", "success tolerance")
    success_rate_deg: float = _positive(0.1, 1e4, "deg/s", "success tolerance")
    success_hold_time: float = _noise(
        300.0, 1e6, "s", "the tolerances must hold this long (one not shorter than the time "
                         "limit makes every episode a failure: allowed, for short test episodes)")
    max_episode_steps: int = schema.integer(
        2000, 1, 10**9, unit="steps",
        doc="time limit: the episode is truncated after this many steps of dt (every adapter "
            "reads it)")
    arrival_time: float = _noise(
        0.0, 1e9, "s",
        "fixed arrival time: the reward's position terms and hold bonus count from this time "
        "on (0: from the start)")

    def _check(self):
        q = self.target_quaternion
        if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-6:
            raise FieldError("target_quaternion", f"must be a unit quaternion (scalar first), "
                                                  f"got {list(q)}")
        self._check_geometry()

    def _check_geometry(self):
        """The start must not already end the episode, whatever the noise draws."""
        p0 = np.asarray(self.start_position)
        spread = math.sqrt(3.0) * self.start_position_noise
        closest = float(np.linalg.norm(p0)) - spread
        if closest <= self.keep_out_radius:
            raise FieldError(
                "start_position",
                f"{p0.tolist()} with noise {self.start_position_noise} m can start within "
                f"{closest:.3g} m of the leader, inside task.keep_out_radius = "
                f"{self.keep_out_radius} m",
            )
        if self.randomize_target and self.target_distribution == "shell":
            self._check_shell(p0, spread)
            return
        pd = np.asarray(self.target_position)
        t_spread = math.sqrt(3.0) * self.target_position_range if self.randomize_target else 0.0
        if float(np.linalg.norm(pd)) - t_spread <= self.keep_out_radius:
            raise FieldError(
                "target_position",
                f"{pd.tolist()} (range {t_spread / math.sqrt(3):g} m) can lie inside "
                f"task.keep_out_radius = {self.keep_out_radius} m",
            )
        farthest = float(np.linalg.norm(pd - p0)) + spread + t_spread
        if farthest >= self.escape_radius:
            raise FieldError(
                "escape_radius",
                f"= {self.escape_radius} m must exceed the largest start distance to the "
                f"target, {farthest:.4g} m",
            )


    def _check_shell(self, p0, spread):
        r_in, r_out = self.target_radius_range
        if r_in > r_out:
            raise FieldError("target_radius_range", f"must have inner <= outer radius, got "
                                                    f"{list(self.target_radius_range)}")
        if r_in <= self.keep_out_radius:
            raise FieldError(
                "target_radius_range",
                f"inner radius {r_in:g} m must exceed task.keep_out_radius = "
                f"{self.keep_out_radius} m (a target inside the keep-out sphere is a collision)")
        farthest = float(np.linalg.norm(p0)) + spread + r_out
        if farthest >= self.escape_radius:
            raise FieldError(
                "escape_radius",
                f"= {self.escape_radius} m must exceed the largest start distance to the "
                f"target, {farthest:.4g} m",
            )


def _weight(default, doc):
    return schema.number(default, 0.0, 1e3, doc=doc)


@schema.section
class RewardConfig(Section):
    """Guidance field and reward weights (see the environment's docstring, "Rewards").

    Guidance (the shaping that worked in calibration: linear, uncapped terms rewarding the match
    to a guidance field): commanded velocity v_c = -sat(k_p e_p, v_max) and rate
    w_c = -sat(k_q phi, w_max), sat() limiting the norm. Terms: -w_pos |e_p| / position_scale,
    -w_att theta / pi, -w_vel |v - v_c| / velocity_scale, -w_rate |w_r - w_c| / rate_scale,
    sum_k w_k exp(-|e_p| / s_k), sum_k w_k exp(-theta / s_k), -(w_F |a_F| + w_T |a_T|) (a_F, a_T:
    force and torque parts of the clipped action), and on termination
    (min(r, 0) - r_max) / (1 - terminal_gamma).
    """

    _path = "reward"
    guidance_position_gain: float = _positive(0.04, 10.0, "1/s", "k_p")
    guidance_max_speed: float = _positive(0.3, 10.0, "m/s", "v_max")
    guidance_attitude_gain: float = _positive(0.08, 10.0, "1/s", "k_q")
    guidance_max_rate: float = _positive(0.03, 1.0, "rad/s", "w_max")
    position_weight: float = _weight(0.1, "w_pos")
    position_scale: float = _positive(100.0, 1e5, "m", "position term scale")
    attitude_weight: float = _weight(0.1, "w_att")
    velocity_weight: float = _weight(1.0, "w_vel")
    velocity_scale: float = _positive(0.3, 100.0, "m/s", "velocity term scale")
    rate_weight: float = _weight(1.0, "w_rate")
    rate_scale: float = _positive(0.03, 10.0, "rad/s", "rate term scale")
    position_kernel_weights: tuple = schema.vector((0.5, 0.5), 2, 0.0, 1e5,
                                                   doc="w_k of the position kernels")
    position_kernel_scales: tuple = schema.vector((1.0, 0.1), 2, 0.0, 1e5, lo_open=True,
                                                  unit="m", doc="s_k of the position kernels")
    attitude_kernel_weights: tuple = schema.vector((0.5, 0.5), 2, 0.0, 1e5,
                                                   doc="w_k of the attitude kernels")
    attitude_kernel_scales_deg: tuple = schema.vector(
        (1.0, 0.1), 2, 0.0, 1e5, lo_open=True, unit="deg", doc="s_k of the attitude kernels")
    force_weight: float = _weight(0.05, "w_F")
    torque_weight: float = _weight(0.01, "w_T")
    terminal_gamma: float = schema.number(
        0.99, 0.0, 0.9999, doc="gamma of the terminal reward; use at least the agent's discount")
    fuel_weight: float = schema.number(
        0.0, 0.0, 1e5, unit="1/(m/s)",
        doc="w_dv: -w_dv |F| dt / m_f per step, the delta-v increment (in the ctrl term)")
    progress_weight: float = schema.number(
        0.0, 0.0, 1e3, unit="1/m",
        doc="w_pr: +w_pr (|e_p| before the step - |e_p| after it) per step (in the position "
            "term; it sums to w_pr (|e_p(0)| - |e_p(end)|) whatever the path)")
    hold_bonus: float = schema.number(
        0.0, 0.0, 1e3,
        doc="b: +b per step inside every success tolerance from task.arrival_time on (in the "
            "position_fine term)")

    @property
    def max_reward(self):
        """The largest per-step reward (all kernels at their peak and the hold bonus paid,
        every penalty zero)."""
        kernels = sum(self.position_kernel_weights) + sum(self.attitude_kernel_weights)
        return kernels + self.hold_bonus if self.hold_bonus else kernels


@schema.section
class ObservationConfig(Section):
    """Scales of the observation (see the environment's docstring, "Observation Space"): coarse
    features are the quantity divided by its scale, clipped to +-``clip``; fine features are
    tanh(quantity / scale)."""

    _path = "observation"
    position_scale: float = _positive(100.0, 1e6, "m", "coarse e_p scale")
    velocity_scale: float = _positive(0.3, 1e6, "m/s", "coarse v scale")
    rate_scale: float = _positive(0.1, 1e6, "rad/s", "coarse w_r scale")
    fine_position: float = _positive(3.0, 1e6, "m", "fine e_p scale")
    fine_velocity: float = _positive(0.03, 1e6, "m/s", "fine v scale")
    fine_angle: float = _positive(0.05, 1e6, "rad", "fine phi scale")
    fine_rate: float = _positive(0.003, 1e6, "rad/s", "fine w_r scale")
    target_scale: float = _positive(100.0, 1e6, "m", "randomised target p_d scale")
    clip: float = schema.number(10.0, 1.0, 1e4, doc="bound of the coarse features")
    guidance_features: bool = schema.flag(
        False, doc="observe the guidance errors v - v_c and w_r - w_c (12 more features), the "
                   "errors the reward's velocity and rate terms price")
    time_to_go: bool = schema.flag(
        False, doc="observe the time to go (2 more features): (T - t) / T and "
                   "(task.arrival_time - t) / T, T = task.max_episode_steps dt")
