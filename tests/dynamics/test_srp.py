"""Differential solar radiation pressure (cannonball model, Sun fixed in ECI): off by default,
validated against a hand computation, and the kernel held equal to the matrix form with it on."""

import numpy as np
import pytest

from formation_env.config import EnvConfig, make_config
from formation_env.dynamics import layout as L
from formation_env.dynamics.integrators import derivative
from formation_env.dynamics.model import derivative_reference
from formation_env.dynamics.params import ModelParams, Perturbations, Spacecraft
from formation_env.dynamics.state import make_state

from .conftest import ALL_MODES, full_params, random_states

#: By hand: P_sun C_r A / m = 4.56e-6 N/m^2 * 1.3 * 1 m^2 / 100 kg.
A_SRP = 5.928e-8  # m/s^2
NONE = dict(j2=False, drag=False, gravity_gradient=False)


def _state(p):
    """Leader at (7000 km, 0, 0) moving along +y: LVLH = ECI axes; follower at p, at rest."""
    return make_state([7e6, 0.0, 0.0], [0.0, 7.5e3, 0.0], p, [0.0, 0.0, 0.0])


def _dv(params, p=(0.0, -10.0, 0.0)):
    return derivative(_state(p), np.zeros(6), params.pack())[0]


def test_off_by_default():
    assert not EnvConfig().scenario.perturbations.srp
    assert ModelParams().pack()[L.USE_SRP] == 0.0


@pytest.mark.parametrize("sun", [(1.0, 0.0, 0.0), (0.0, 3.0, 4.0)])
def test_controlled_leader_follower_feels_the_full_srp(sun):
    off = _dv(ModelParams(leader_mode="controlled", perturbations=Perturbations(**NONE)))
    on = _dv(ModelParams(leader_mode="controlled",
                         perturbations=Perturbations(**NONE, srp=True, sun_direction=sun)))
    s = np.asarray(sun) / np.linalg.norm(sun)  # LVLH = ECI here
    np.testing.assert_allclose(on[L.V] - off[L.V], -A_SRP * s, rtol=1e-6, atol=1e-22)
    np.testing.assert_array_equal(on[L.V_L], off[L.V_L])  # the leader is kept Keplerian


def test_free_leader_sees_only_the_difference():
    """At p = 0 (at the leader: no transport terms from the frame's changed rotation)."""
    pert_on = Perturbations(**NONE, srp=True, sun_direction=(0.0, 1.0, 0.0))
    same = _dv(ModelParams(leader_mode="free", perturbations=pert_on), p=(0.0, 0.0, 0.0))
    off = _dv(ModelParams(leader_mode="free", perturbations=Perturbations(**NONE)), (0.0,) * 3)
    np.testing.assert_allclose(same[L.V] - off[L.V], 0.0, atol=1e-20)  # identical spacecraft
    np.testing.assert_allclose(same[L.V_L] - off[L.V_L], [0.0, -A_SRP, 0.0], rtol=1e-6,
                               atol=1e-12)
    big = Spacecraft(srp_area=3.0, reflectivity=1.3, name="follower")  # 3x the area
    diff = _dv(ModelParams(leader_mode="free", follower=big, perturbations=pert_on), (0.0,) * 3)
    np.testing.assert_allclose(diff[L.V] - off[L.V], [0.0, -2.0 * A_SRP, 0.0], rtol=1e-6,
                               atol=1e-20)


@pytest.mark.parametrize(("leader_mode", "attitude", "force_frame"), ALL_MODES[::3])
def test_kernel_equals_matrix_form_with_srp(rng, leader_mode, attitude, force_frame):
    prm = full_params(leader_mode, attitude, force_frame, srp=True,
                      sun_direction=(0.3, -0.8, 0.5)).pack()
    X = random_states(rng, 8)
    fast = derivative(X, np.zeros(6), prm)
    ref = derivative_reference(X, np.zeros(6), prm)
    scale = np.abs(ref).max(axis=0) + 1e-30
    # rounding: a free leader's relative acceleration (scale ~5e-4 m/s^2) is formed from terms
    # ~1e-2 m/s^2, measured 4.9e-12 of its scale (7.0e-12 with other random states); SRP itself
    # is ~1e-4 of that scale, so a 1e-6 relative error in it still shows
    assert np.max(np.abs(fast - ref) / scale) < 1e-10


def test_config_validation():
    cfg = make_config(perturbations={"srp": True, "sun_direction": [0.0, 0.0, 2.0]},
                      follower={"srp_area": 2.0, "reflectivity": 1.8})
    assert cfg.scenario.model_params().pack()[L.SUN].tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match=r"scenario.perturbations.sun_direction must not be zero"):
        make_config(perturbations={"sun_direction": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"scenario.follower.reflectivity must be in \[0, 2\]"):
        make_config(follower={"reflectivity": 2.5})
