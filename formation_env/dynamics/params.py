"""Physical parameters of the formation model: typed, validated, packed into one float vector.

``ModelParams(...).pack()`` gives the ``(PARAM_SIZE,)`` float64 vector that the matrix model and
the compiled kernel read (layout in :mod:`formation_env.dynamics.layout`). Domain randomisation is
sampling these parameters; a batch of envs may carry one vector each, shape ``(n, PARAM_SIZE)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formation_env import constants
from formation_env.dynamics import layout as L


def _vec3(value, name):
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return arr


@dataclass(frozen=True)
class Spacecraft:
    """One spacecraft.

    Attributes:
        mass: mass [kg], > 0.
        inertia: inertia matrix about the centre of mass in body axes [kg m^2]: a (3,) diagonal
            or a (3, 3) symmetric positive-definite matrix.
        drag_area: cross-section facing the flow [m^2], >= 0 (constant: no attitude dependence).
        drag_coefficient: C_d [-], >= 0.
        cp_offset: centre of pressure relative to the centre of mass, body axes [m]; it only
            matters when the drag torque is switched on.
    """

    mass: float = 100.0
    inertia: tuple = (0.06, 0.06, 0.003)
    drag_area: float = 1.0
    drag_coefficient: float = 2.2
    cp_offset: tuple = (0.0, 0.0, 0.0)
    name: str = field(default="spacecraft", compare=False)

    def __post_init__(self):
        n = self.name
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"{n}.mass must be > 0 kg, got {self.mass}")
        J = self.inertia_matrix
        if not np.allclose(J, J.T, rtol=0, atol=1e-12 * np.abs(J).max()):
            raise ValueError(f"{n}.inertia must be symmetric, got {J.tolist()}")
        if np.linalg.eigvalsh(J).min() <= 0:
            raise ValueError(f"{n}.inertia must be positive definite, got {J.tolist()}")
        if not (np.isfinite(self.drag_area) and self.drag_area >= 0):
            raise ValueError(f"{n}.drag_area must be >= 0 m^2, got {self.drag_area}")
        if not (np.isfinite(self.drag_coefficient) and self.drag_coefficient >= 0):
            raise ValueError(f"{n}.drag_coefficient must be >= 0, got {self.drag_coefficient}")
        _vec3(self.cp_offset, f"{n}.cp_offset")

    @property
    def inertia_matrix(self):
        """(3, 3) inertia matrix [kg m^2]."""
        J = np.asarray(self.inertia, dtype=float)
        if J.shape == (3,):
            J = np.diag(J)
        if J.shape != (3, 3) or not np.all(np.isfinite(J)):
            raise ValueError(
                f"{self.name}.inertia must be 3 diagonal values or a 3x3 matrix, "
                f"got {self.inertia!r}"
            )
        return J


@dataclass(frozen=True)
class Perturbations:
    """Which perturbations act. Each is a switch; forces act on both spacecraft in the ``free``
    leader mode and on the follower alone in the ``controlled`` mode (the leader's own control
    cancels its perturbation forces). Torques act on the follower, and on the leader when its
    attitude is ``rigid``."""

    j2: bool = True
    drag: bool = True
    gravity_gradient: bool = True
    drag_torque: bool = False


@dataclass(frozen=True)
class ModelParams:
    """Everything the dynamics need.

    Attributes:
        leader, follower: the two spacecraft.
        perturbations: switches (:class:`Perturbations`).
        leader_mode: ``"controlled"`` -- the seed's leader, perfectly controlled on a Keplerian
            orbit, the follower feeling its full perturbations (W = f_df); ``"free"`` -- both
            spacecraft perturbed, W the differential perturbation.
        leader_attitude: ``"lvlh"`` (leader body frame held on LVLH), ``"inertial"`` (held fixed
            in ECI) or ``"rigid"`` (propagated as a torque-driven rigid body).
        force_frame: axes of the follower's force input: ``"lvlh"`` or ``"body"``.
        mu, r_earth, j2, omega_earth: constants [SI] (defaults from :mod:`formation_env.constants`).
    """

    leader: Spacecraft = field(default_factory=lambda: Spacecraft(name="leader"))
    follower: Spacecraft = field(default_factory=lambda: Spacecraft(name="follower"))
    perturbations: Perturbations = field(default_factory=Perturbations)
    leader_mode: str = "free"
    leader_attitude: str = "lvlh"
    force_frame: str = "lvlh"
    mu: float = constants.MU_EARTH
    r_earth: float = constants.R_EARTH
    j2: float = constants.J2_EARTH
    omega_earth: float = constants.OMEGA_EARTH

    def __post_init__(self):
        for name, allowed in (
            ("leader_mode", L.LEADER_MODES),
            ("leader_attitude", L.LEADER_ATTITUDES),
            ("force_frame", L.FORCE_FRAMES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("mu", "r_earth"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        for name in ("j2", "omega_earth"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")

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
        prm[L.LEADER_MODE] = L.LEADER_MODES.index(self.leader_mode)
        prm[L.LEADER_ATTITUDE] = L.LEADER_ATTITUDES.index(self.leader_attitude)
        prm[L.FORCE_FRAME] = L.FORCE_FRAMES.index(self.force_frame)
        return prm
