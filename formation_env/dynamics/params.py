"""Physical parameters of the formation model: typed, validated, packed into one float vector.

These classes are also the user-facing configuration of the physics (``scenario.leader``,
``scenario.follower``, ``scenario.perturbations`` of :mod:`formation_env.config`): each field,
its default, range and unit is declared once here (:mod:`formation_env.schema`).

``ModelParams(...).pack()`` gives the ``(PARAM_SIZE,)`` float64 vector that the matrix model and
the compiled kernel read (layout in :mod:`formation_env.dynamics.layout`). Domain randomisation is
sampling these parameters; a batch of envs may carry one vector each, shape ``(n, PARAM_SIZE)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formation_env import constants, schema
from formation_env.dynamics import layout as L
from formation_env.schema import FieldError, Section

_INERTIA_ELEMENT = schema.Number(0.0, 1e6, lo_open=True, unit="kg m^2")


@dataclass(frozen=True)
class InertiaCheck:
    """3 positive diagonal values or a 3x3 symmetric positive-definite matrix [kg m^2]."""

    unit: str = "kg m^2"
    element: schema.Number = _INERTIA_ELEMENT

    def allowed(self, with_unit=True):
        return "3 diagonal values in (0, 1e6], or a 3x3 symmetric positive-definite matrix"

    def __call__(self, name, value):
        try:
            J = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            J = None
        if J is None or J.shape not in ((3,), (3, 3)) or not np.all(np.isfinite(J)):
            raise FieldError(name, f"must be 3 diagonal values or a 3x3 matrix of finite "
                                   f"numbers, got {value!r}")
        if J.shape == (3,):
            if J.min() <= 0.0:
                k = int(np.argmin(J))
                raise FieldError(name, f"must be positive definite, got diagonal {J.tolist()} "
                                       f"({{where}}{name}[{k}] must be in "
                                       f"{self.element.allowed()})")
            return tuple(self.element(f"{name}[{k}]", float(v)) for k, v in enumerate(J))
        if not np.allclose(J, J.T, rtol=0.0, atol=1e-12 * np.abs(J).max()):
            raise FieldError(name, f"must be symmetric, got {J.tolist()}")
        if np.linalg.eigvalsh(J).min() <= 0.0:
            raise FieldError(name, f"must be positive definite, got {J.tolist()}")
        return tuple(tuple(float(v) for v in row) for row in J)


@schema.section
class Spacecraft(Section):
    """One spacecraft (``scenario.leader``, ``scenario.follower``). ``name`` labels it in error
    messages only."""

    mass: float = schema.number(100.0, 0.0, 1e5, lo_open=True, unit="kg", doc="mass")
    inertia: tuple = schema.custom(
        (0.06, 0.06, 0.003), InertiaCheck(), doc="inertia about the centre of mass, body axes"
    )
    drag_area: float = schema.number(
        1.0, 0.0, 1e3, unit="m^2", doc="cross-section facing the flow (no attitude dependence)"
    )
    drag_coefficient: float = schema.number(2.2, 0.0, 10.0, doc="C_d")
    cp_offset: tuple = schema.vector(
        (0.0, 0.0, 0.0), 3, -10.0, 10.0, unit="m",
        doc="centre of pressure from the centre of mass, body axes (drag torque only)",
    )
    srp_area: float = schema.number(
        1.0, 0.0, 1e3, unit="m^2", doc="area facing the Sun (cannonball solar radiation pressure)")
    reflectivity: float = schema.number(1.3, 0.0, 2.0, doc="C_r: 1 absorbing, 2 mirror")
    name: str = field(default="spacecraft", compare=False, repr=False)

    def _where(self):
        return self.name

    @property
    def inertia_matrix(self):
        """(3, 3) inertia matrix [kg m^2]."""
        J = np.asarray(self.inertia, dtype=float)
        return np.diag(J) if J.shape == (3,) else J


@schema.section
class Perturbations(Section):
    """Which perturbations act (``scenario.perturbations``). Forces act on both spacecraft in
    the ``free`` leader mode and on the follower alone (in full) in the ``controlled`` mode (the
    leader's own control cancels its perturbation forces). Torques act on the follower, and on
    the leader when its attitude is ``rigid``."""

    _path = "scenario.perturbations"
    j2: bool = schema.flag(True, doc="J2 gravity")
    drag: bool = schema.flag(True, doc="atmospheric drag (piecewise-exponential density)")
    gravity_gradient: bool = schema.flag(True, doc="gravity-gradient torque")
    drag_torque: bool = schema.flag(False, doc="drag torque about the centre of pressure")
    srp: bool = schema.flag(False, doc="solar radiation pressure, cannonball model, no eclipse")
    sun_direction: tuple = schema.vector(
        (1.0, 0.0, 0.0), 3, doc="from the Earth to the Sun, ECI, fixed (normalised, not zero)")

    def _check(self):
        if math.hypot(*self.sun_direction) < 1e-6:
            raise FieldError("sun_direction", f"must not be zero, got {list(self.sun_direction)}")


def leader_mode_field():
    """The ``leader_mode`` declaration (shared by :class:`ModelParams` and the scenario)."""
    return schema.choice("free", L.LEADER_MODES, doc=(
        "free: both spacecraft perturbed, W the differential perturbation; controlled: the "
        "seed's leader, perfectly controlled on a Keplerian orbit, the follower feeling its full "
        "perturbations"))


def leader_attitude_field():
    """The ``leader_attitude`` declaration (shared by :class:`ModelParams` and the scenario)."""
    return schema.choice("lvlh", L.LEADER_ATTITUDES, doc=(
        "lvlh: held on LVLH; inertial: held fixed in ECI; rigid: torque-driven rigid body "
        "(the non-LVLH modes start aligned with LVLH, rigid with LVLH's angular velocity)"))


def force_frame_field():
    """The ``force_frame`` declaration (shared by :class:`ModelParams` and the actuators)."""
    return schema.choice("lvlh", L.FORCE_FRAMES, doc=(
        "axes of the follower's force: the leader's LVLH axes or the follower's body axes"))


@schema.section
class ModelParams(Section):
    """Everything the dynamics need: the two spacecraft, the perturbation switches, the modes and
    Earth's constants [SI] (defaults from :mod:`formation_env.constants`)."""

    leader: Spacecraft = schema.subsection(lambda: Spacecraft(name="leader"), doc="the leader")
    follower: Spacecraft = schema.subsection(lambda: Spacecraft(name="follower"),
                                             doc="the follower")
    perturbations: Perturbations = schema.subsection(Perturbations, doc="switches")
    leader_mode: str = leader_mode_field()
    leader_attitude: str = leader_attitude_field()
    force_frame: str = force_frame_field()
    mu: float = schema.number(constants.MU_EARTH, 0.0, lo_open=True, unit="m^3/s^2",
                              doc="Earth's gravitational parameter")
    r_earth: float = schema.number(constants.R_EARTH, 0.0, lo_open=True, unit="m",
                                   doc="Earth's equatorial radius")
    j2: float = schema.number(constants.J2_EARTH, -math.inf, doc="second zonal harmonic")
    omega_earth: float = schema.number(constants.OMEGA_EARTH, -math.inf, unit="rad/s",
                                       doc="Earth's rotation rate")

    def pack(self):
        """The parameter vector, shape ``(PARAM_SIZE,)`` float64."""
        prm = np.zeros(L.PARAM_SIZE)
        prm[[L.MU, L.RE, L.J2, L.WE]] = self.mu, self.r_earth, self.j2, self.omega_earth
        prm[L.M_F], prm[L.M_L] = self.follower.mass, self.leader.mass
        Jf, Jl = self.follower.inertia_matrix, self.leader.inertia_matrix
        prm[L.J_F], prm[L.J_L] = Jf.ravel(), Jl.ravel()
        prm[L.JINV_F], prm[L.JINV_L] = np.linalg.inv(Jf).ravel(), np.linalg.inv(Jl).ravel()
        prm[L.CDA_F] = self.follower.drag_coefficient * self.follower.drag_area
        prm[L.CDA_L] = self.leader.drag_coefficient * self.leader.drag_area
        prm[L.CP_F], prm[L.CP_L] = self.follower.cp_offset, self.leader.cp_offset
        pert = self.perturbations
        prm[[L.USE_J2, L.USE_DRAG, L.USE_GG, L.USE_DRAG_TORQUE]] = (
            pert.j2,
            pert.drag,
            pert.gravity_gradient,
            pert.drag_torque,
        )
        prm[L.LEADER_MODE] = L.LEADER_MODE_CODES[self.leader_mode]
        prm[L.LEADER_ATTITUDE] = L.LEADER_ATTITUDE_CODES[self.leader_attitude]
        prm[L.FORCE_FRAME] = L.FORCE_FRAME_CODES[self.force_frame]
        prm[L.USE_SRP], prm[L.P_SUN] = pert.srp, constants.SOLAR_PRESSURE
        prm[L.CRA_F] = self.follower.reflectivity * self.follower.srp_area
        prm[L.CRA_L] = self.leader.reflectivity * self.leader.srp_area
        prm[L.SUN] = np.asarray(pert.sun_direction) / np.linalg.norm(pert.sun_direction)
        return prm
