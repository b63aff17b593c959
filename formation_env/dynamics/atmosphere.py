"""Atmospheric density: Vallado's piecewise-exponential model.

Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed., Table 8-4: for a geometric
altitude h in the band [h0, h1), rho(h) = rho0 * exp(-(h - h0) / H). Altitude is taken over a
spherical Earth of radius ``R_EARTH`` (h = |r| - R_E), the usual choice for this table. Below
0 m the first band is used, above 1000 km the last one.

The table is not smooth at the band edges: the scale height jumps there (by up to 48 %, so the
density's derivative is discontinuous) and so does the density itself, since the tabulated base
densities are rounded (by up to 1.6e-5 relative above 150 km, 1.4e-3 at 25 km). A fixed-step
integrator only sees this as a small local error; an adaptive one must stop at the edges
(:func:`band_index` and :data:`BAND_EDGES` serve
:func:`formation_env.dynamics.integrators.solve_adaptive`, which does).
"""

from __future__ import annotations

import numpy as np

# base altitude [m], base density [kg/m^3], scale height [m]
VALLADO_TABLE = np.array(
    [
        [0.0, 1.225, 7.249],
        [25.0, 3.899e-2, 6.349],
        [30.0, 1.774e-2, 6.682],
        [40.0, 3.972e-3, 7.554],
        [50.0, 1.057e-3, 8.382],
        [60.0, 3.206e-4, 7.714],
        [70.0, 8.770e-5, 6.549],
        [80.0, 1.905e-5, 5.799],
        [90.0, 3.396e-6, 5.382],
        [100.0, 5.297e-7, 5.877],
        [110.0, 9.661e-8, 7.263],
        [120.0, 2.438e-8, 9.473],
        [130.0, 8.484e-9, 12.636],
        [140.0, 3.845e-9, 16.149],
        [150.0, 2.070e-9, 22.523],
        [180.0, 5.464e-10, 29.740],
        [200.0, 2.789e-10, 37.105],
        [250.0, 7.248e-11, 45.546],
        [300.0, 2.418e-11, 53.628],
        [350.0, 9.518e-12, 53.298],
        [400.0, 3.725e-12, 58.515],
        [450.0, 1.585e-12, 60.828],
        [500.0, 6.967e-13, 63.822],
        [600.0, 1.454e-13, 71.835],
        [700.0, 3.614e-14, 88.667],
        [800.0, 1.170e-14, 124.64],
        [900.0, 5.245e-15, 181.05],
        [1000.0, 3.019e-15, 268.00],
    ]
) * np.array([1e3, 1.0, 1e3])

H0 = np.ascontiguousarray(VALLADO_TABLE[:, 0])
RHO0 = np.ascontiguousarray(VALLADO_TABLE[:, 1])
SCALE = np.ascontiguousarray(VALLADO_TABLE[:, 2])


def density(altitude):
    """Density [kg/m^3] at geometric altitude ``altitude`` [m], any shape."""
    h = np.asarray(altitude, dtype=float)
    k = np.clip(np.searchsorted(H0, h, side="right") - 1, 0, len(H0) - 1)
    return RHO0[k] * np.exp(-(h - H0[k]) / SCALE[k])


def density_and_scale(altitude):
    """Density [kg/m^3] and the local scale height [m] (d rho/dh = -rho / H)."""
    h = np.asarray(altitude, dtype=float)
    k = np.clip(np.searchsorted(H0, h, side="right") - 1, 0, len(H0) - 1)
    return RHO0[k] * np.exp(-(h - H0[k]) / SCALE[k]), SCALE[k]


#: The altitudes [m] where one band ends and the next begins (the table's base altitudes above 0).
BAND_EDGES = np.ascontiguousarray(H0[1:])


def band_index(altitude):
    """Index of the table row (band) that :func:`density` uses at ``altitude`` [m], any shape.

    Band ``k`` holds ``[H0[k], H0[k + 1])``; band 0 also everything below 0 m, the last band
    everything above 1000 km. The band's edges are ``BAND_EDGES[k - 1]`` and ``BAND_EDGES[k]``.
    """
    h = np.asarray(altitude, dtype=float)
    return np.clip(np.searchsorted(H0, h, side="right") - 1, 0, len(H0) - 1)
