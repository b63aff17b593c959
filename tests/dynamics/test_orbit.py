import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation_env.constants import MU_EARTH
from formation_env.dynamics.orbit import (
    Elements,
    anomaly_rates,
    eci_to_elements,
    elements_to_eci,
    mean_from_true,
    solve_kepler,
    true_from_mean,
)

angles = st.floats(0.0, 2 * np.pi - 1e-6)
ecc = st.floats(0.0, 0.9)


@given(st.floats(-10, 10), ecc)
def test_kepler_equation_residual(M, e):
    E = solve_kepler(M, e)
    assert abs(E - e * np.sin(E) - M) < 1e-12


@given(angles, ecc)
def test_true_mean_round_trip(nu, e):
    nu2 = true_from_mean(mean_from_true(nu, e), e) % (2 * np.pi)
    assert np.isclose(np.cos(nu2), np.cos(nu), atol=1e-10)
    assert np.isclose(np.sin(nu2), np.sin(nu), atol=1e-10)


@given(ecc, st.floats(0.01, np.pi - 0.01), angles, angles, angles)
@settings(max_examples=50)
def test_elements_eci_round_trip(e, i, raan, argp, nu):
    el = Elements(a=8e6, e=e, i=i, raan=raan, argp=argp, nu=nu)
    r, v = elements_to_eci(el)
    r2, v2 = elements_to_eci(eci_to_elements(r, v))
    np.testing.assert_allclose(r2, r, atol=1e-5)
    np.testing.assert_allclose(v2, v, atol=1e-8)
    # energy and angular momentum are those of the ellipse
    assert np.isclose(v @ v / 2 - MU_EARTH / np.linalg.norm(r), -MU_EARTH / (2 * el.a))
    assert np.isclose(np.linalg.norm(np.cross(r, v)), np.sqrt(MU_EARTH * el.p))


def test_anomaly_rates_against_finite_differences_of_kepler():
    """nu_dot, nu_ddot and r_dot of docs/model.md, correction 2, against the Kepler time history."""
    a, e = 8276.25e3, 0.2
    n = np.sqrt(MU_EARTH / a**3)
    t = np.linspace(0.0, 7000.0, 71)
    h = 0.5
    nu = lambda tt: np.unwrap(true_from_mean(n * tt, e))  # noqa: E731
    _, r_dot, nu_dot, nu_ddot = anomaly_rates(nu(t), a, e)
    nd_fd = (nu(t + h) - nu(t - h)) / (2 * h)
    ndd_fd = (nu(t + h) - 2 * nu(t) + nu(t - h)) / h**2
    np.testing.assert_allclose(nu_dot, nd_fd, rtol=1e-7)
    np.testing.assert_allclose(nu_ddot, ndd_fd, atol=1e-6 * np.abs(nu_ddot).max())
    r_fd = lambda tt: anomaly_rates(nu(tt), a, e)[0]  # noqa: E731
    # 4th-order stencil (measured 4.6e-9 m/s off): the 2nd-order one's truncation error,
    # h^2 r_dddot / 6, was 7.1e-5 m/s at perigee, within 1.4x of the tolerance
    r_dot_fd = (8.0 * (r_fd(t + h) - r_fd(t - h)) - r_fd(t + 2 * h) + r_fd(t - 2 * h)) / (12 * h)
    np.testing.assert_allclose(r_dot, r_dot_fd, atol=1e-5)


def test_seed_orbit_numbers():
    """Correction 20: a = 8276.25 km, period 7493 s, perigee speed sqrt(mu (1 + e) / r_p)."""
    el = Elements.from_perigee(6621e3, 0.2, np.deg2rad(10))
    assert np.isclose(el.a, 8276.25e3)
    assert abs(el.period() - 7493.1) < 0.1
    r, v = elements_to_eci(el)
    np.testing.assert_allclose(r, [6621e3, 0, 0])
    vp = np.sqrt(MU_EARTH * 1.2 / 6621e3)
    np.testing.assert_allclose(
        v, vp * np.array([0, np.cos(np.deg2rad(10)), np.sin(np.deg2rad(10))])
    )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(a=8e6, e=1.0, i=0.1), "orbit.e"),
        (dict(a=8e6, e=-0.1, i=0.1), "orbit.e"),
        (dict(a=-1.0, e=0.1, i=0.1), "orbit.a"),
        (dict(a=8e6, e=0.1, i=4.0), "orbit.i"),
        (dict(a=8e6, e=0.1, i=np.nan), "orbit.i"),
    ],
)
def test_invalid_elements_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        Elements(**kwargs)
    if "e" in kwargs and kwargs["e"] >= 1:
        with pytest.raises(ValueError, match="eccentricity"):
            Elements.from_perigee(6621e3, kwargs["e"], 0.1)
