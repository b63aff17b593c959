"""Typed, validated configuration of the docking task, ``FormationDock6DOF-v0``.

A :class:`DockConfig` has four sections: ``scenario`` (the physics: the same
:class:`~formation_env.config.ScenarioConfig` as Formation6DOF's, with the defaults of
:func:`dock_scenario`: a 500 kg asymmetric target on a 400 km orbit and a 100 kg chaser with
5 N thrusters), ``docking`` (:class:`DockingConfig`: ports, target attitude, start,
corridor, keep-out, speed limit, contact gate, time limit, shield), ``reward``
(:class:`DockRewardConfig`) and ``observation`` (:class:`DockObservationConfig`). Every field
is declared once with :mod:`formation_env.schema`: a bad value raises ``ValueError`` naming its
full path (``docking.corridor_half_angle_deg``), the value and the allowed range.

The docking task sets two scenario fields itself: the leader's attitude model follows
``docking.target_attitude`` (``lvlh`` -> held on LVLH, ``inertial`` -> inertially fixed,
``tumbling`` -> a free rigid body) and the chaser's thrusters fire in its body axes; a scenario
that sets either another way is refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from formation_env import schema
from formation_env.config import ScenarioConfig, merge_overrides
from formation_env.schema import FieldError, Section

#: docking.target_attitude -> the leader attitude model of the physics core.
TARGET_ATTITUDES = {"lvlh": "lvlh", "inertial": "inertial", "tumbling": "rigid"}


def _positive(default, hi, unit="", doc=""):
    return schema.number(default, 0.0, hi, lo_open=True, unit=unit, doc=doc)


def _nonneg(default, hi, unit="", doc=""):
    return schema.number(default, 0.0, hi, unit=unit, doc=doc)


def dock_scenario() -> ScenarioConfig:
    """The docking task's default physics: a near-circular 400 km orbit (i 51.6 deg, e 0.0005),
    J2, drag and gravity gradient on; the target (leader) 500 kg with inertia diag(400, 300,
    200) kg m^2 (asymmetric: a tumbling target nutates); the chaser (follower) 100 kg,
    diag(10, 10, 8) kg m^2, 5 N per axis and 0.05 N m per axis, thrust in body axes; 1 s steps
    of 2 RK4 substeps."""
    return ScenarioConfig.from_dict({
        "orbit": {"perigee_radius": 6778000.0, "eccentricity": 0.0005, "inclination_deg": 51.6},
        "leader": {"mass": 500.0, "inertia": [400.0, 300.0, 200.0], "drag_area": 4.0},
        "follower": {"mass": 100.0, "inertia": [10.0, 10.0, 8.0]},
        "actuators": {"max_force": 5.0, "max_torque": 0.05, "force_frame": "body"},
    })


def _unit(name, v):
    n = math.sqrt(sum(c * c for c in v))
    if abs(n - 1.0) > 1e-6:
        raise FieldError(name, f"must be a unit vector, got {list(v)} (norm {n:.6g})")


@schema.section
class DockingConfig(Section):
    """Ports, target attitude, start, constraints, contact gate and shield of the docking task.

    Port-relative coordinates: delta = the chaser's port point minus the target's port point,
    in target body axes; s = delta . a_t (the axial distance in front of the port face), the
    lateral offset |delta - s a_t|, the range |delta|. The corridor is the frustum
    ``s >= 0, lateral <= gate_lateral + s tan(corridor_half_angle)``; within
    ``corridor_range`` of the port the chaser's port must stay inside it, and inside the
    keep-out sphere (``keep_out_radius`` about the target's centre of mass) likewise. The
    speed |d delta / dt| (seen from the target body) must stay below
    ``speed_limit_base + speed_limit_slope * range``. Contact: the chaser's port crosses the
    port face (s = 0) within ``contact_radius`` of the axis; it docks when the lateral offset,
    the closing speed, the attitude error from ``docked_quaternion`` and the relative rate are
    all inside the gate, and collides otherwise.
    """

    _path = "docking"
    target_attitude: str = schema.choice(
        "lvlh", tuple(TARGET_ATTITUDES),
        doc="the target's attitude: lvlh (held on LVLH), inertial (inertially fixed), tumbling "
            "(a free rigid body spinning at tumble_rate_deg about a random axis)")
    tumble_rate_deg: float = _nonneg(2.0, 10.0, "deg/s",
                                     "tumbling: the target's start rate relative to LVLH")
    target_attitude_range_deg: float = _nonneg(
        0.0, 180.0, "deg", "inertial, tumbling: the target's start attitude is LVLH times a "
                           "rotation of angle ~ U(0, x) about a random axis")
    target_port_position: tuple = schema.vector((0.0, -2.0, 0.0), 3, -100.0, 100.0, unit="m",
                                                doc="the target's port, target body axes")
    target_port_axis: tuple = schema.vector((0.0, -1.0, 0.0), 3, -1.0, 1.0,
                                            doc="its outward axis a_t (unit), target body axes")
    chaser_port_position: tuple = schema.vector((0.0, 1.0, 0.0), 3, -100.0, 100.0, unit="m",
                                                doc="the chaser's port, chaser body axes")
    chaser_port_axis: tuple = schema.vector((0.0, 1.0, 0.0), 3, -1.0, 1.0,
                                            doc="its outward axis a_c (unit), chaser body axes")
    docked_quaternion: tuple = schema.vector(
        (1.0, 0.0, 0.0, 0.0), 4, -1.0, 1.0,
        doc="q_dock: the docked attitude, chaser body relative to target body, scalar first "
            "(unit; it must turn a_c into -a_t)")
    start_range: tuple = schema.vector((50.0, 200.0), 2, 0.0, 1e4, lo_open=True, unit="m",
                                       doc="start range of the ports ~ U(low, high)")
    start_cone_deg: float = _nonneg(30.0, 90.0, "deg",
                                    "the start direction is uniform on the cap within this "
                                    "angle of the port axis")
    start_velocity_noise: float = _nonneg(0.05, 1.0, "m/s", "half-width per axis (LVLH)")
    start_attitude_noise_deg: float = _nonneg(10.0, 180.0, "deg",
                                              "half-width per rotation-vector axis around "
                                              "q_dock")
    start_rate_noise_deg: float = _nonneg(0.2, 30.0, "deg/s",
                                          "half-width per axis of w_r (relative to the target)")
    corridor_half_angle_deg: float = schema.number(20.0, 0.0, 89.0, lo_open=True, unit="deg",
                                                   doc="half-angle of the approach corridor")
    corridor_range: float = _positive(20.0, 1e4, "m", "the corridor binds within this range")
    keep_out_radius: float = _nonneg(10.0, 1e4, "m",
                                     "keep-out sphere about the target's centre of mass "
                                     "(0: none); entered only inside the corridor")
    speed_limit_base: float = _positive(0.2, 100.0, "m/s", "v0 of |v| <= v0 + k range")
    speed_limit_slope: float = _nonneg(0.002, 10.0, "1/s", "k of |v| <= v0 + k range")
    contact_radius: float = _positive(0.5, 100.0, "m",
                                      "crossing the port face within this lateral offset is "
                                      "contact")
    gate_lateral: float = _positive(0.05, 10.0, "m", "contact gate: lateral offset")
    gate_speed: tuple = schema.vector((0.01, 0.05), 2, 0.0, 10.0, unit="m/s",
                                      doc="contact gate: closing speed in [low, high]")
    gate_attitude_deg: float = _positive(2.0, 180.0, "deg", "contact gate: attitude error")
    gate_rate_deg: float = _positive(0.2, 100.0, "deg/s", "contact gate: |w_r|")
    escape_range: float = _positive(400.0, 1e5, "m", "the episode ends beyond this range")
    max_rate: float = _positive(0.5, 10.0, "rad/s", "tumbling limit on |w_r|")
    max_episode_steps: int = schema.integer(2000, 1, 10**9, unit="steps", doc="time limit")
    shield: bool = schema.flag(False, doc="run-time assurance: filter every action (the batch "
                                          "core's; the DockShield wrapper is the same filter)")
    shield_braking: float = schema.number(
        0.5, 0.0, 1.0, lo_open=True,
        doc="the shield plans to brake with this fraction of the thrust limit")
    shield_margin: float = _nonneg(0.01, 100.0, "m", "the shield's distance margin")
    shield_max_rate_deg: float = _nonneg(
        1.0, 100.0, "deg/s", "within corridor_range the shield clamps the torque so that each "
                             "axis of |w_r| stays below this (0: off)")

    def _check(self):
        for name in ("target_port_axis", "chaser_port_axis"):
            _unit(name, getattr(self, name))
        q = np.asarray(self.docked_quaternion)
        if abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
            raise FieldError("docked_quaternion",
                             f"must be a unit quaternion (scalar first), got {q.tolist()}")
        eta, e = q[0], q[1:]
        a_c = np.asarray(self.chaser_port_axis)
        turned = a_c + 2.0 * eta * np.cross(e, a_c) + 2.0 * np.cross(e, np.cross(e, a_c))
        if float(np.linalg.norm(turned + np.asarray(self.target_port_axis))) > 1e-6:
            raise FieldError("docked_quaternion",
                             f"must turn chaser_port_axis {list(self.chaser_port_axis)} into "
                             f"-target_port_axis; it gives {np.round(turned, 6).tolist()}")
        self._check_ranges()

    def _check_ranges(self):
        lo, hi = self.start_range
        if lo > hi:
            raise FieldError("start_range", f"must have low <= high, got {list(self.start_range)}")
        if lo <= self.corridor_range:
            raise FieldError("start_range", f"low {lo:g} m must exceed corridor_range = "
                                            f"{self.corridor_range:g} m (the start is outside "
                                            f"the corridor's reach)")
        if hi >= self.escape_range:
            raise FieldError("escape_range", f"= {self.escape_range:g} m must exceed the "
                                             f"largest start range {hi:g} m")
        glo, ghi = self.gate_speed
        if not 0.0 <= glo <= ghi <= self.speed_limit_base:
            raise FieldError("gate_speed", f"must satisfy 0 <= low <= high <= speed_limit_base "
                                           f"= {self.speed_limit_base:g} m/s, got "
                                           f"{list(self.gate_speed)}")
        if self.gate_lateral > self.contact_radius:
            raise FieldError("gate_lateral", f"must not exceed contact_radius = "
                                             f"{self.contact_radius:g} m, got {self.gate_lateral}")


def _weight(default, doc):
    return schema.number(default, 0.0, 1e3, doc=doc)


@schema.section
class DockRewardConfig(Section):
    """The guidance field along the corridor and the reward weights.

    Guidance (:mod:`formation_env.task.docking_terms`): on spheres about the port, slide
    toward the port axis at -sat(lateral_gain * arc, lateral_max_speed), hold at 1.2 corridor
    ranges until inside the inner half of the corridor, then fly in at min(dock_speed +
    approach_gain * s, speed_fraction * limit(range)); the commanded rate -sat(attitude_gain phi,
    max_rate). Terms: -w_vel |v - v_c| / velocity_scale, -w_rate |w_r - w_c| / rate_scale,
    -w_att theta / pi, range kernels sum_k w_k exp(-range / s_k), attitude kernels, the effort
    -(w_F |a_F| + w_T |a_T|), a time cost -time_weight r_max per step (with the default 1 no
    step pays); on a failure (min(r, 0) - r_max) / (1 - terminal_gamma), on
    docking + dock_bonus r_max / (1 - terminal_gamma) (with dock_bonus > 1 docking beats any
    continuation by a margin: hovering at the port never pays as much).
    """

    _path = "reward"
    approach_gain: float = _positive(0.01, 10.0, "1/s", "k_a")
    dock_speed: float = _positive(0.03, 1.0, "m/s", "closing speed commanded at the face")
    lateral_gain: float = _positive(0.05, 10.0, "1/s", "k_l")
    lateral_max_speed: float = _positive(0.2, 10.0, "m/s", "lateral speed limit")
    speed_fraction: float = schema.number(0.8, 0.0, 1.0, lo_open=True,
                                          doc="the guidance flies at most this fraction of "
                                              "the speed limit")
    attitude_gain: float = _positive(0.08, 10.0, "1/s", "k_q")
    max_rate: float = _positive(0.03, 1.0, "rad/s", "w_max")
    velocity_weight: float = _weight(1.0, "w_vel")
    velocity_scale: float = _positive(0.1, 100.0, "m/s", "velocity term scale")
    rate_weight: float = _weight(1.0, "w_rate")
    rate_scale: float = _positive(0.03, 10.0, "rad/s", "rate term scale")
    attitude_weight: float = _weight(0.1, "w_att")
    range_kernel_weights: tuple = schema.vector((0.5, 0.5), 2, 0.0, 1e5,
                                                doc="w_k of the range kernels")
    range_kernel_scales: tuple = schema.vector((10.0, 1.0), 2, 0.0, 1e5, lo_open=True,
                                               unit="m", doc="s_k of the range kernels")
    attitude_kernel_weights: tuple = schema.vector((0.5, 0.5), 2, 0.0, 1e5,
                                                   doc="w_k of the attitude kernels")
    attitude_kernel_scales_deg: tuple = schema.vector((2.0, 0.5), 2, 0.0, 1e5, lo_open=True,
                                                      unit="deg",
                                                      doc="s_k of the attitude kernels")
    force_weight: float = _weight(0.05, "w_F")
    torque_weight: float = _weight(0.01, "w_T")
    terminal_gamma: float = schema.number(0.99, 0.0, 0.9999, doc="gamma of the terminal reward")
    time_weight: float = schema.number(1.0, 0.0, 100.0,
                                       doc="-time_weight r_max per step (1: no step pays)")
    dock_bonus: float = schema.number(2.0, 0.0, 100.0,
                                      doc="docking pays dock_bonus r_max / (1 - terminal_gamma)")

    @property
    def max_reward(self):
        """The largest per-step reward (every kernel at its peak, every penalty zero)."""
        return sum(self.range_kernel_weights) + sum(self.attitude_kernel_weights)


@schema.section
class DockObservationConfig(Section):
    """Scales of the observation: coarse features are the quantity over its scale, clipped to
    +-``clip``; fine ones tanh(quantity / scale)."""

    _path = "observation"
    position_scale: float = _positive(100.0, 1e6, "m", "coarse port offset scale")
    velocity_scale: float = _positive(0.3, 1e6, "m/s", "coarse velocity scale")
    rate_scale: float = _positive(0.1, 1e6, "rad/s", "coarse rate scale")
    fine_position: float = _positive(1.0, 1e6, "m", "fine port offset scale")
    fine_velocity: float = _positive(0.03, 1e6, "m/s", "fine velocity scale")
    fine_angle: float = _positive(0.05, 1e6, "rad", "fine attitude scale")
    fine_rate: float = _positive(0.003, 1e6, "rad/s", "fine rate scale")
    clip: float = schema.number(10.0, 1.0, 1e4, doc="bound of the coarse features")


@schema.section
class DockConfig(Section):
    """The whole configuration of ``FormationDock6DOF-v0``."""

    scenario: ScenarioConfig = schema.subsection(dock_scenario, doc="the physics")
    docking: DockingConfig = schema.subsection(DockingConfig, doc="the docking task")
    reward: DockRewardConfig = schema.subsection(DockRewardConfig, doc="guidance and weights")
    observation: DockObservationConfig = schema.subsection(DockObservationConfig, doc="scales")

    def _check(self):
        sc = self.scenario
        if sc.leader_attitude != "lvlh":
            raise FieldError("scenario.leader_attitude",
                             f"is set by docking.target_attitude (one of "
                             f"{list(TARGET_ATTITUDES)}); leave it at 'lvlh', got "
                             f"{sc.leader_attitude!r}")
        if sc.actuators.force_frame != "body":
            raise FieldError("scenario.actuators.force_frame",
                             f"must be 'body' (the chaser's thrusters fire in its body axes), "
                             f"got {sc.actuators.force_frame!r}")
        if sc.realistic:
            raise FieldError("scenario", "navigation, actuator and dispersion errors are not "
                                         "modelled by the docking task yet: leave "
                                         "scenario.navigation, the actuators' error fields and "
                                         "scenario.dispersion at zero")

    def physics(self) -> ScenarioConfig:
        """The scenario the core steps: ``scenario`` with the leader attitude model of
        ``docking.target_attitude``."""
        data = self.scenario.to_dict()
        data["leader_attitude"] = TARGET_ATTITUDES[self.docking.target_attitude]
        return ScenarioConfig.from_dict(data)

    def replace(self, **overrides) -> DockConfig:
        """A copy with ``gym.make``-style overrides merged in: the sections ``scenario``,
        ``docking``, ``reward``, ``observation`` (mappings merged key by key)."""
        if not overrides:
            return self
        data = self.to_dict()
        for key, value in overrides.items():
            if key not in data:
                raise ValueError(f"unknown argument {key!r} for FormationDock6DOF-v0; allowed: "
                                 f"{sorted(data)}")
            if isinstance(value, Section):
                value = value.to_dict()
            data[key] = merge_overrides(data[key], value)
        return DockConfig.from_dict(data)


def make_dock_config(config: DockConfig | Mapping | None = None, **overrides) -> DockConfig:
    """A :class:`DockConfig` from None (the defaults), a mapping or a DockConfig, with
    overrides merged in."""
    if config is None:
        config = DockConfig()
    elif isinstance(config, Mapping):
        config = DockConfig.from_dict(config)
    elif not isinstance(config, DockConfig):
        raise ValueError(f"config must be a DockConfig, a mapping or None, got {config!r}")
    return config.replace(**overrides)




def config_tables() -> str:
    """docs/docking_config.md: the docking sections' field tables, generated from the
    declarations (a test holds the file equal to it; regenerate with ``python -m
    formation_env.dock.config > docs/docking_config.md``)."""
    out = ["# Docking configuration reference", "",
           "Generated from the declarations in `formation_env/dock/config.py`",
           "(`python -m formation_env.dock.config > docs/docking_config.md`). `gym.make(",
           '"FormationDock6DOF-v0", ...)` takes the sections `scenario` (the fields of',
           "[the configuration reference](config.md)'s `scenario`, with the docking defaults",
           "below), `docking`, `reward` and `observation` as mappings merged key by key.", "",
           "## `scenario` defaults", "", " ".join(dock_scenario.__doc__.split()), ""]
    for path, cls in (("docking", DockingConfig), ("reward", DockRewardConfig),
                      ("observation", DockObservationConfig)):
        out += [f"## `{path}`", "", " ".join((cls.__doc__ or "").split("\n\n")[0].split()), "",
                cls.table(), ""]
    return "\n".join(out)


if __name__ == "__main__":
    print(config_tables(), end="")
