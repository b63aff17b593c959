"""The perturbing accelerations on tuples (J2 and J3 with their jerks, drag, solar radiation
pressure), compiled for the kernel.

The same models as the readable numpy ones in :mod:`formation_env.dynamics.perturbations` (and
:func:`formation_env.dynamics.model.j3_acceleration`), which the tests hold the kernel equal
to, written on 3-tuples (:mod:`formation_env.dynamics.vec3`) for any one set of axes: the pole
``k`` (unit) is given in the axes of the position, so the same code serves ECI and LVLH. Each is
inlined into :mod:`formation_env.dynamics.kernel` (an edit here recompiles it:
:mod:`.compile_cache` keys the cache entries on all the package's numba sources).
"""

from __future__ import annotations

from numba import njit

from formation_env.dynamics.vec3 import add, dot, norm, scale

_CACHE = True


@njit(cache=_CACHE, inline="always")
def j2_acc(r, k, c):
    """J2 acceleration at position r, pole k (unit, same axes), c = 3/2 mu J2 R_E^2."""
    rn = norm(r)
    z = dot(k, r)
    f = -c / rn**5
    g = 1.0 - 5.0 * z * z / (rn * rn)
    return (
        f * (g * r[0] + 2.0 * z * k[0]),
        f * (g * r[1] + 2.0 * z * k[1]),
        f * (g * r[2] + 2.0 * z * k[2]),
    )


@njit(cache=_CACHE, inline="always")
def j2_jerk(r, v, k, c):
    """Time derivative of the J2 acceleration along (r, v), for a pole k fixed in these axes."""
    rn = norm(r)
    rd = dot(r, v) / rn
    z = dot(k, r)
    zd = dot(k, v)
    f = rn**-5 - 5.0 * z * z * rn**-7
    fd = -5.0 * rn**-6 * rd - 5.0 * (2.0 * z * zd * rn**-7 - 7.0 * z * z * rn**-8 * rd)
    gd = 2.0 * zd * rn**-5 - 10.0 * z * rn**-6 * rd
    return scale(-c, add(add(scale(fd, r), scale(f, v)), scale(gd, k)))


@njit(cache=_CACHE, inline="always")
def j3_acc(r, k, c):
    """J3 acceleration at position r, pole k (unit, same axes), c = 5/2 mu J3 R_E^3:
    -(c / r^7) [(3 z - 7 z^3 / r^2) r + (3 z^2 - 3 r^2 / 5) k], z = k . r (Vallado's
    component form written for any axes; the gradient of -(mu / r) J3 (R_E / r)^3 P3(z / r))."""
    rn = norm(r)
    z = dot(k, r)
    r2 = rn * rn
    f = -c / rn**7
    g = 3.0 * z - 7.0 * z * z * z / r2
    h = 3.0 * z * z - 0.6 * r2
    return (f * (g * r[0] + h * k[0]), f * (g * r[1] + h * k[1]), f * (g * r[2] + h * k[2]))


@njit(cache=_CACHE, inline="always")
def j3_jerk(r, v, k, c):
    """Time derivative of the J3 acceleration along (r, v), for a pole k fixed in these axes:
    a = -c (A r + B k), A = 3 z r^-7 - 7 z^3 r^-9, B = 3 z^2 r^-7 - 3/5 r^-5."""
    rn = norm(r)
    rd = dot(r, v) / rn
    z = dot(k, r)
    zd = dot(k, v)
    A = 3.0 * z * rn**-7 - 7.0 * z**3 * rn**-9
    Ad = 3.0 * zd * rn**-7 - 21.0 * z * rn**-8 * rd - 21.0 * z * z * zd * rn**-9 \
        + 63.0 * z**3 * rn**-10 * rd
    Bd = 6.0 * z * zd * rn**-7 - 21.0 * z * z * rn**-8 * rd + 3.0 * rn**-6 * rd
    return scale(-c, add(add(scale(Ad, r), scale(A, v)), scale(Bd, k)))


@njit(cache=_CACHE, inline="always")
def drag_acc(rho_atm, u, beta):
    """Drag acceleration for air-relative velocity u; beta = C_d A / (2 m)."""
    s = -beta * rho_atm * norm(u)
    return scale(s, u)


@njit(cache=_CACHE, inline="always")
def srp_acc(p_sun, cra, m, sun):
    """Cannonball solar radiation pressure acceleration -P_sun C_r A / m s: P_sun [N/m^2], C_r A
    [m^2], m [kg], s the unit vector to the Sun."""
    return scale(-p_sun * cra / m, sun)
