"""Perturbation models as pure functions on arrays (batch-first, SI units, any one set of axes).

These are the readable reference; :mod:`formation_env.dynamics.accelerations` has the compiled
copies (on tuples, inlined into :mod:`formation_env.dynamics.kernel`) that the tests hold equal
to them. Every function takes the Earth's pole ``pole`` (unit vector) in the same axes as the
position, so the same code serves ECI and LVLH components.
"""

from __future__ import annotations

import numpy as np

from formation_env import constants
from formation_env.dynamics.atmosphere import density_and_scale


def _dot(a, b):
    return np.sum(a * b, axis=-1, keepdims=True)


def j2_acceleration(r, pole, mu=constants.MU_EARTH, j2=constants.J2_EARTH, r_e=constants.R_EARTH):
    """J2 acceleration [m/s^2] at position r [m] (docs/model.md, "Perturbations").

    a = -(3 mu J2 R_E^2 / (2 |r|^5)) [(1 - 5 (k.r)^2 / |r|^2) r + 2 (k.r) k], k = ``pole``.
    """
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    z = _dot(pole, r)
    c = 1.5 * mu * j2 * r_e**2
    return -c / rn**5 * ((1.0 - 5.0 * z**2 / rn**2) * r + 2.0 * z * pole)


def j2_jerk(r, v, pole, mu=constants.MU_EARTH, j2=constants.J2_EARTH, r_e=constants.R_EARTH):
    """d/dt of :func:`j2_acceleration` along r_dot = v, for a pole fixed in these axes [m/s^3]."""
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    rd = _dot(r, v) / rn
    z, zd = _dot(pole, r), _dot(pole, v)
    f = rn**-5 - 5.0 * z**2 * rn**-7
    fd = -5.0 * rn**-6 * rd - 5.0 * (2.0 * z * zd * rn**-7 - 7.0 * z**2 * rn**-8 * rd)
    gd = 2.0 * zd * rn**-5 - 10.0 * z * rn**-6 * rd
    c = 1.5 * mu * j2 * r_e**2
    return -c * (fd * r + f * v + gd * pole)


def air_velocity(r, v, pole, omega_earth=constants.OMEGA_EARTH):
    """Velocity relative to the co-rotating atmosphere: v - omega_E (k x r) [m/s]."""
    return v - omega_earth * np.cross(pole, r)


def drag_acceleration(
    r, v, pole, cd_area, mass, omega_earth=constants.OMEGA_EARTH, r_e=constants.R_EARTH
):
    """Drag acceleration [m/s^2]: -1/2 rho(h) (C_d A / m) |u| u, u the air-relative velocity.

    ``v`` is the inertial velocity [m/s] in the axes of r, ``cd_area`` = C_d A [m^2], ``mass`` [kg].
    """
    u = air_velocity(r, v, pole, omega_earth)
    rho, _ = density_and_scale(np.linalg.norm(r, axis=-1, keepdims=True) - r_e)
    return (
        -0.5
        * rho
        * np.asarray(cd_area)[..., None]
        / np.asarray(mass)[..., None]
        * (np.linalg.norm(u, axis=-1, keepdims=True) * u)
    )


def drag_jerk(
    r, v, a, pole, cd_area, mass, omega_earth=constants.OMEGA_EARTH, r_e=constants.R_EARTH
):
    """d/dt of :func:`drag_acceleration` (inertial axes) given the total acceleration ``a``."""
    u = air_velocity(r, v, pole, omega_earth)
    ud = a - omega_earth * np.cross(pole, v)
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    rho, scale = density_and_scale(rn - r_e)
    rhod = -rho * (_dot(r, v) / rn) / scale
    un = np.linalg.norm(u, axis=-1, keepdims=True)
    und = _dot(u, ud) / un
    beta = 0.5 * np.asarray(cd_area)[..., None] / np.asarray(mass)[..., None]
    return -beta * ((rhod * un + rho * und) * u + rho * un * ud)


def gravity_gradient_torque(r_body, inertia, mu=constants.MU_EARTH):
    """Gravity-gradient torque [N m]: 3 mu / |r|^5 (r_b x J r_b), r_b in body axes [m]."""
    rn = np.linalg.norm(r_body, axis=-1, keepdims=True)
    return 3.0 * mu / rn**5 * np.cross(r_body, np.einsum("...ij,...j->...i", inertia, r_body))


def drag_torque(cp_offset, drag_force_body):
    """Drag torque [N m]: r_cp x F_D, both in body axes."""
    return np.cross(cp_offset, drag_force_body)
