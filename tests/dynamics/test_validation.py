"""Bad input gets a clear error that names the field and the allowed range."""

import numpy as np
import pytest

from formation_env.dynamics.integrators import rk4_step
from formation_env.dynamics.params import ModelParams, Spacecraft
from formation_env.dynamics.state import make_state
from formation_env.simulation import seed_scenario, simulate

R, V = np.array([7e6, 0, 0]), np.array([0, 7.5e3, 0])


def test_non_unit_relative_quaternion():
    with pytest.raises(ValueError, match=r"q_r must be a unit quaternion"):
        make_state(R, V, [0, -10, 0], [0, 0, 0], q_r=[1.0, 0.1, 0, 0])


def test_non_unit_leader_quaternion():
    with pytest.raises(ValueError, match=r"q_il must be a unit quaternion"):
        make_state(R, V, [0, -10, 0], [0, 0, 0], q_il=[0.5, 0, 0, 0])


def test_nan_position():
    with pytest.raises(ValueError, match=r"p must be finite"):
        make_state(R, V, [0, np.nan, 0], [0, 0, 0])


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("leader_mode", "perfect", "controlled"),
        ("leader_attitude", "spinning", "rigid"),
        ("force_frame", "eci", "body"),
    ],
)
def test_unknown_mode(field, value, allowed):
    with pytest.raises(ValueError, match=rf"{field} must be one of .*{allowed}.*{value}"):
        ModelParams(**{field: value})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(mass=-1.0), r"follower\.mass must be > 0 kg"),
        (dict(mass=np.nan), r"follower\.mass must be > 0 kg"),
        (dict(inertia=(0.06, -0.06, 0.003)), r"follower\.inertia must be positive definite"),
        (dict(inertia=((1, 2, 0), (0, 1, 0), (0, 0, 1))), r"follower\.inertia must be symmetric"),
        (dict(inertia=(1.0, 2.0)), r"follower\.inertia must be 3 diagonal values"),
        (dict(drag_area=-1.0), r"follower\.drag_area must be >= 0"),
        (dict(cp_offset=(0, 0)), r"follower\.cp_offset must be 3 finite numbers"),
    ],
)
def test_invalid_spacecraft(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Spacecraft(name="follower", **kwargs)


def test_wrong_shapes_at_the_integrator():
    params, x0 = seed_scenario()
    prm = params.pack()
    with pytest.raises(ValueError, match=r"state must have shape \(n, 26\)"):
        rk4_step(x0[:10], np.zeros(6), prm, 1.0)
    with pytest.raises(ValueError, match=r"input u must have shape \(6,\) or \(1, 6\)"):
        rk4_step(x0, np.zeros(3), prm, 1.0)
    with pytest.raises(ValueError, match=r"params must have shape"):
        rk4_step(x0, np.zeros(6), prm[:5], 1.0)
    with pytest.raises(ValueError, match=r"dt must be > 0 s"):
        rk4_step(x0, np.zeros(6), prm, -1.0)
    with pytest.raises(ValueError, match=r"substeps must be an integer >= 1"):
        rk4_step(x0, np.zeros(6), prm, 1.0, substeps=0)


def test_simulate_checks_histories_and_times():
    params, x0 = seed_scenario()
    t = np.arange(5.0)
    with pytest.raises(ValueError, match=r"force must have shape \(3,\) or \(len\(t\) - 1, 3\)"):
        simulate(params, x0, t, force=np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"torque must be finite"):
        simulate(params, x0, t, torque=[np.inf, 0, 0])
    with pytest.raises(ValueError, match=r"strictly increasing"):
        simulate(params, x0, t[::-1])
    with pytest.raises(ValueError, match=r"method must be 'rk4' or 'adaptive'"):
        simulate(params, x0, t, method="euler")
