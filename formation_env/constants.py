"""Physical constants, SI units, with their sources.

Every module takes these from here; nothing else in the package hard-codes them. A constant that
belongs to one optional perturbation (the solar radiation pressure, J3) is instead the default of
its own field of :class:`~formation_env.dynamics.params.ModelParams`, declared there with its
source, so that adding a perturbation stays within params.py, kernel.py and model.py.
"""

#: Earth's gravitational parameter [m^3/s^2] (WGS 84 / EGM 96).
MU_EARTH = 3.986004418e14
#: Earth's equatorial radius [m] (WGS 84).
R_EARTH = 6378137.0
#: Second zonal harmonic, unnormalised [-] (EGM 2008: 1.08262668e-3).
J2_EARTH = 1.08262668e-3
#: Earth's rotation rate [rad/s] (IERS, sidereal).
OMEGA_EARTH = 7.292115e-5
