"""The leader's orbit: Kepler's equation, true-anomaly rates, Keplerian elements <-> ECI.

Angles in radians, lengths in metres. ``argp`` is the argument of perigee and ``raan`` the right
ascension of the ascending node (the seed's omega and Omega; docs/model.md, correction 3, names
them apart from the angular velocity). The ECI <-> perifocal rotation is the active one,
``R^i_l = Rz(raan) Rx(i) Rz(argp + nu)`` (correction 3).

:func:`orbital_phase` is the one definition of the orbital phase (cos nu, sin nu) of a state,
compiled (numba, inlined by the compiled pass of :mod:`formation_env.core`: the observation's
``phase`` feature) and callable from Python; :func:`eci_to_elements` gives the same nu (the
tests hold them equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from formation_env.constants import MU_EARTH
from formation_env.dynamics.frames import rot_x, rot_z


@dataclass(frozen=True)
class Elements:
    """Keplerian elements of an elliptic orbit.

    Attributes:
        a: semi-major axis [m], > 0.
        e: eccentricity [-], in [0, 1).
        i: inclination [rad], in [0, pi].
        raan: right ascension of the ascending node [rad].
        argp: argument of perigee [rad].
        nu: true anomaly [rad].
    """

    a: float
    e: float
    i: float
    raan: float = 0.0
    argp: float = 0.0
    nu: float = 0.0

    def __post_init__(self):
        for name in ("a", "e", "i", "raan", "argp", "nu"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"orbit.{name} must be finite, got {getattr(self, name)}")
        if not 0.0 <= self.e < 1.0:
            raise ValueError(f"orbit.e (eccentricity) must be in [0, 1), got {self.e}")
        if self.a <= 0.0:
            raise ValueError(f"orbit.a (semi-major axis) must be > 0 m, got {self.a}")
        if not 0.0 <= self.i <= np.pi:
            raise ValueError(f"orbit.i (inclination) must be in [0, pi] rad, got {self.i}")

    @classmethod
    def from_perigee(cls, r_p, e, i, raan=0.0, argp=0.0, nu=0.0, mu=MU_EARTH):
        """Elements from the perigee radius ``r_p`` [m]: a = r_p / (1 - e)."""
        if not 0.0 <= e < 1.0:
            raise ValueError(f"orbit.e (eccentricity) must be in [0, 1), got {e}")
        return cls(a=r_p / (1.0 - e), e=e, i=i, raan=raan, argp=argp, nu=nu)

    @property
    def p(self):
        """Semi-latus rectum l = a (1 - e^2) [m]."""
        return self.a * (1.0 - self.e**2)

    def period(self, mu=MU_EARTH):
        """Orbital period [s]."""
        return 2.0 * np.pi * np.sqrt(self.a**3 / mu)


def solve_kepler(M, e, tol=1e-14, max_iter=50):
    """Eccentric anomaly E [rad] from the mean anomaly M [rad]: M = E - e sin E (Newton)."""
    M = np.asarray(M, dtype=float)
    e = np.asarray(e, dtype=float)
    E = np.where(e < 0.8, M, np.pi * np.ones_like(M))
    for _ in range(max_iter):
        dE = (E - e * np.sin(E) - M) / (1.0 - e * np.cos(E))
        E = E - dE
        if np.all(np.abs(dE) < tol):
            break
    return E


def true_from_mean(M, e):
    """True anomaly nu [rad] from the mean anomaly M [rad]."""
    E = solve_kepler(M, e)
    return 2.0 * np.arctan2(np.sqrt(1.0 + e) * np.sin(E / 2.0), np.sqrt(1.0 - e) * np.cos(E / 2.0))


def mean_from_true(nu, e):
    """Mean anomaly M [rad] from the true anomaly nu [rad]."""
    E = 2.0 * np.arctan2(np.sqrt(1.0 - e) * np.sin(nu / 2.0), np.sqrt(1.0 + e) * np.cos(nu / 2.0))
    return E - e * np.sin(E)


def anomaly_rates(nu, a, e, mu=MU_EARTH):
    """r, r_dot, nu_dot, nu_ddot on a Keplerian orbit (docs/model.md, correction 2).

    With l = a (1 - e^2): r = l / (1 + e cos nu), r_dot = sqrt(mu / l) e sin nu,
    nu_dot = sqrt(mu / l^3) (1 + e cos nu)^2, nu_ddot = -2 r_dot nu_dot / r.
    Returns four arrays [m, m/s, rad/s, rad/s^2] of nu's shape.
    """
    nu = np.asarray(nu, dtype=float)
    l = a * (1.0 - e**2)
    k = 1.0 + e * np.cos(nu)
    r = l / k
    r_dot = np.sqrt(mu / l) * e * np.sin(nu)
    nu_dot = np.sqrt(mu / l**3) * k**2
    nu_ddot = -2.0 * r_dot * nu_dot / r
    return r, r_dot, nu_dot, nu_ddot


def elements_to_eci(el: Elements, mu=MU_EARTH):
    """ECI position [m] and velocity [m/s] of the orbit at true anomaly ``el.nu``. ``(3,), (3,)``.

    v = (mu / h) [e sin nu e_r + (1 + e cos nu) e_theta] (docs/model.md, correction 4).
    """
    l = el.p
    h = np.sqrt(mu * l)
    r = l / (1.0 + el.e * np.cos(el.nu))
    R_il = rot_z(el.raan) @ rot_x(el.i) @ rot_z(el.argp + el.nu)
    r_vec = R_il @ np.array([r, 0.0, 0.0])
    v_vec = R_il @ (mu / h * np.array([el.e * np.sin(el.nu), 1.0 + el.e * np.cos(el.nu), 0.0]))
    return r_vec, v_vec


def eci_to_elements(r, v, mu=MU_EARTH) -> Elements:
    """Keplerian elements of the osculating orbit through ECI r [m], v [m/s]."""
    r = np.asarray(r, dtype=float)
    v = np.asarray(v, dtype=float)
    h = np.cross(r, v)
    hn = np.linalg.norm(h)
    rn = np.linalg.norm(r)
    e_vec = np.cross(v, h) / mu - r / rn
    e = float(np.linalg.norm(e_vec))
    energy = v @ v / 2.0 - mu / rn
    a = -mu / (2.0 * energy)
    i = float(np.arccos(np.clip(h[2] / hn, -1.0, 1.0)))
    n_vec = np.cross([0.0, 0.0, 1.0], h)
    nn = np.linalg.norm(n_vec)
    if nn < 1e-12 * hn:  # equatorial: node along x
        n_hat = np.array([1.0, 0.0, 0.0])
    else:
        n_hat = n_vec / nn
    raan = float(np.arctan2(n_hat[1], n_hat[0]) % (2 * np.pi))
    m_hat = np.cross(h / hn, n_hat)
    u = float(np.arctan2(r @ m_hat, r @ n_hat))  # argument of latitude
    if e < 1e-12:  # circular: perigee at the node
        argp = 0.0
    else:
        argp = float(np.arctan2(e_vec @ m_hat, e_vec @ n_hat))
    nu = (u - argp) % (2 * np.pi)
    return Elements(a=float(a), e=e, i=i, raan=raan, argp=argp % (2 * np.pi), nu=nu)


@njit(cache=True, inline="always")
def orbital_phase(rx, ry, rz, ux, uy, uz, mu):
    """(cos nu, sin nu) of the osculating orbit through ECI r = (rx, ry, rz) [m], v = (ux, uy,
    uz) [m/s] ((1, 0) when nearly circular: |e| <= 1e-9): the angle from the eccentricity
    vector e = v x h / mu - r / |r| to r, signed about h = r x v."""
    hx, hy, hz = ry * uz - rz * uy, rz * ux - rx * uz, rx * uy - ry * ux
    rn = math.sqrt(rx * rx + ry * ry + rz * rz)
    qx = (uy * hz - uz * hy) / mu - rx / rn
    qy = (uz * hx - ux * hz) / mu - ry / rn
    qz = (ux * hy - uy * hx) / mu - rz / rn
    ecc = math.sqrt(qx * qx + qy * qy + qz * qz)
    if ecc <= 1e-9:
        return 1.0, 0.0
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    cos_nu = (qx * rx + qy * ry + qz * rz) / (ecc * rn)
    cx, cy, cz = qy * rz - qz * ry, qz * rx - qx * rz, qx * ry - qy * rx
    return cos_nu, (hx * cx + hy * cy + hz * cz) / (hn * ecc * rn)
