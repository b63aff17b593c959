"""Physical parameters of the formation model: typed, validated, packed into one float vector.

These classes are also the user-facing configuration of the physics (``scenario.leader``,
``scenario.follower``, ``scenario.perturbations`` of :mod:`formation_env.config`): each field,
its default, range and unit is declared once here (:mod:`formation_env.schema`).

``ModelParams(...).pack()`` gives the ``(PARAM_SIZE,)`` float64 vector that the matrix model and
the compiled kernel read. That vector is declared at the end of this module, :data:`PARAMS`: each
block with its index name, meaning and how it is packed from :class:`ModelParams`, so a new
perturbation adds its fields and its blocks here and nowhere else (the kernel and the matrix form
read the blocks through :mod:`formation_env.dynamics.layout`, which re-exports the names).
Domain randomisation is sampling these parameters; a batch of envs may carry one vector each,
shape ``(n, PARAM_SIZE)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formation_env import constants, schema
from formation_env.dynamics import packing as K
from formation_env.dynamics.packing import Layout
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


def rigid_body_problem(J) -> str | None:
    """Why J (3, 3) [kg m^2] is no rigid body's inertia, or None: every rigid body's principal
    moments obey J_i <= J_j + J_k (equality: a flat plate). The physics integrates any
    symmetric positive-definite J all the same (the tests' fixtures include such ones)."""
    principal = np.linalg.eigvalsh(np.asarray(J, dtype=float))
    big = float(np.max(principal))
    rest = float(np.sum(principal)) - big
    if big <= rest * (1.0 + 1e-9):
        return None
    return (f"its largest principal moment {big:.6g} kg m^2 exceeds the sum of the other two "
            f"{rest:.6g} kg m^2 (no rigid body's does: each must be <= the sum of the others)")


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
    j3: bool = schema.flag(False, doc="J3 gravity (third zonal harmonic)")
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
    return schema.choice("free", K.LEADER_MODES, doc=(
        "free: both spacecraft perturbed, W the differential perturbation; controlled: the "
        "seed's leader, perfectly controlled on a Keplerian orbit, the follower feeling its full "
        "perturbations"))


def leader_attitude_field():
    """The ``leader_attitude`` declaration (shared by :class:`ModelParams` and the scenario)."""
    return schema.choice("lvlh", K.LEADER_ATTITUDES, doc=(
        "lvlh: held on LVLH; inertial: held fixed in ECI; rigid: torque-driven rigid body "
        "(the non-LVLH modes start aligned with LVLH, rigid with LVLH's angular velocity)"))


def force_frame_field():
    """The ``force_frame`` declaration (shared by :class:`ModelParams` and the actuators)."""
    return schema.choice("lvlh", K.FORCE_FRAMES, doc=(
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

    #: J3 = -C30 (unnormalised) = -sqrt(7) * 9.57254e-7 (EGM-96's normalised C30) = -2.53266e-6,
    #: the value of Vallado, Fundamentals of Astrodynamics and Applications, 4th ed.
    j3: float = schema.number(-2.53266e-6, -math.inf, doc="third zonal harmonic, unnormalised")
    solar_pressure: float = schema.number(
        4.56e-6, 0.0, unit="N/m^2",
        doc="solar radiation pressure at 1 AU on an absorbing surface (Vallado, 4.56e-6)")

    def pack(self):
        """The parameter vector, shape ``(PARAM_SIZE,)`` float64 (the blocks of :data:`PARAMS`)."""
        return PARAMS.pack(self)


def _unit(v):
    return np.asarray(v) / np.linalg.norm(v)


# --- the parameter vector prm (PARAM_SIZE,) or (n, PARAM_SIZE): block, meaning, packing -------
# m is the ModelParams being packed. New blocks go at the end (the indices of the others stay).
PARAMS = Layout("Parameters ``prm`` (PARAM_SIZE,), float64 (packed by ``ModelParams.pack``):")
MU = PARAMS.add("MU", 1, "mu", "Earth's gravitational parameter [m^3/s^2]", pack=lambda m: m.mu)
RE = PARAMS.add("RE", 1, "R_E", "Earth's equatorial radius [m]", pack=lambda m: m.r_earth)
J2 = PARAMS.add("J2", 1, "J_2", "second zonal harmonic [-]", pack=lambda m: m.j2)
WE = PARAMS.add("WE", 1, "w_E", "Earth's rotation rate [rad/s]", pack=lambda m: m.omega_earth)
M_F = PARAMS.add("M_F", 1, "m_f", "follower mass [kg]", pack=lambda m: m.follower.mass)
M_L = PARAMS.add("M_L", 1, "m_l", "leader mass [kg]", pack=lambda m: m.leader.mass)
J_F = PARAMS.add("J_F", 9, "J_f", "follower inertia, row-major [kg m^2]",
                 pack=lambda m: m.follower.inertia_matrix.ravel())
J_L = PARAMS.add("J_L", 9, "J_l", "leader inertia, row-major [kg m^2]",
                 pack=lambda m: m.leader.inertia_matrix.ravel())
CDA_F = PARAMS.add("CDA_F", 1, "C_d A_f", "follower drag coefficient times area [m^2]",
                   pack=lambda m: m.follower.drag_coefficient * m.follower.drag_area)
CDA_L = PARAMS.add("CDA_L", 1, "C_d A_l", "leader drag coefficient times area [m^2]",
                   pack=lambda m: m.leader.drag_coefficient * m.leader.drag_area)
CP_F = PARAMS.add("CP_F", 3, "c_f", "follower centre of pressure, body axes [m]",
                  pack=lambda m: m.follower.cp_offset)
CP_L = PARAMS.add("CP_L", 3, "c_l", "leader centre of pressure, body axes [m]",
                  pack=lambda m: m.leader.cp_offset)
USE_J2 = PARAMS.add("USE_J2", 1, "use_j2", "1: J2 on", pack=lambda m: m.perturbations.j2)
USE_DRAG = PARAMS.add("USE_DRAG", 1, "use_drag", "1: drag on",
                      pack=lambda m: m.perturbations.drag)
USE_GG = PARAMS.add("USE_GG", 1, "use_gg", "1: gravity-gradient torque on",
                    pack=lambda m: m.perturbations.gravity_gradient)
USE_DRAG_TORQUE = PARAMS.add("USE_DRAG_TORQUE", 1, "use_dtq", "1: drag torque on (with drag)",
                             pack=lambda m: m.perturbations.drag_torque)
LEADER_MODE = PARAMS.add("LEADER_MODE", 1, "mode", "leader mode, LEADER_MODE_CODES",
                         pack=lambda m: K.LEADER_MODE_CODES[m.leader_mode])
LEADER_ATTITUDE = PARAMS.add("LEADER_ATTITUDE", 1, "attitude",
                             "leader attitude, LEADER_ATTITUDE_CODES",
                             pack=lambda m: K.LEADER_ATTITUDE_CODES[m.leader_attitude])
FORCE_FRAME = PARAMS.add("FORCE_FRAME", 1, "frame", "force frame, FORCE_FRAME_CODES",
                         pack=lambda m: K.FORCE_FRAME_CODES[m.force_frame])
JINV_F = PARAMS.add("JINV_F", 9, "J_f^-1", "inverse follower inertia, row-major [1/(kg m^2)]",
                    pack=lambda m: np.linalg.inv(m.follower.inertia_matrix).ravel())
JINV_L = PARAMS.add("JINV_L", 9, "J_l^-1", "inverse leader inertia, row-major [1/(kg m^2)]",
                    pack=lambda m: np.linalg.inv(m.leader.inertia_matrix).ravel())
USE_SRP = PARAMS.add("USE_SRP", 1, "use_srp", "1: solar radiation pressure on",
                     pack=lambda m: m.perturbations.srp)
P_SUN = PARAMS.add("P_SUN", 1, "P_sun", "solar radiation pressure [N/m^2]",
                   pack=lambda m: m.solar_pressure)
CRA_F = PARAMS.add("CRA_F", 1, "C_r A_f", "follower reflectivity coefficient times SRP area [m^2]",
                   pack=lambda m: m.follower.reflectivity * m.follower.srp_area)
CRA_L = PARAMS.add("CRA_L", 1, "C_r A_l", "leader reflectivity coefficient times SRP area [m^2]",
                   pack=lambda m: m.leader.reflectivity * m.leader.srp_area)
SUN = PARAMS.add("SUN", 3, "s", "unit vector from the Earth to the Sun, ECI (fixed)",
                 pack=lambda m: _unit(m.perturbations.sun_direction))
USE_J3 = PARAMS.add("USE_J3", 1, "use_j3", "1: J3 on", pack=lambda m: m.perturbations.j3)
J3 = PARAMS.add("J3", 1, "J_3", "third zonal harmonic [-]", pack=lambda m: m.j3)
PARAM_SIZE = PARAMS.size
