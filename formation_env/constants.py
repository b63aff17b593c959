"""Physical constants, SI units, with their sources.

Every module takes these from here; nothing else in the package hard-codes them.
"""

#: Earth's gravitational parameter [m^3/s^2] (WGS 84 / EGM 96).
MU_EARTH = 3.986004418e14
#: Earth's equatorial radius [m] (WGS 84).
R_EARTH = 6378137.0
#: Second zonal harmonic, unnormalised [-] (EGM 2008: 1.08262668e-3).
J2_EARTH = 1.08262668e-3
#: Earth's rotation rate [rad/s] (IERS, sidereal).
OMEGA_EARTH = 7.292115e-5
#: Solar radiation pressure at 1 AU on a fully absorbing surface [N/m^2] (Vallado, 4.56e-6).
SOLAR_PRESSURE = 4.56e-6
