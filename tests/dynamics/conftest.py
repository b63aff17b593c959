"""Shared builders for the physics tests: random states on the seed's orbit, every model mode."""

import itertools

import numpy as np
import pytest

from formation_env.dynamics.frames import quat_normalize
from formation_env.dynamics.orbit import Elements, elements_to_eci
from formation_env.dynamics.params import ModelParams, Perturbations, Spacecraft

ALL_MODES = list(
    itertools.product(("controlled", "free"), ("lvlh", "inertial", "rigid"), ("lvlh", "body"))
)


def full_params(leader_mode="free", leader_attitude="rigid", force_frame="lvlh", **pert):
    """Every perturbation on, a non-diagonal follower inertia and centre-of-pressure offsets.

    The follower's inertia has principal moments ~0.0601, 0.0499 and 0.012 kg m^2 (a physical
    body: each at most the sum of the others, as params.py requires; its zz moment was 0.003,
    which broke that)."""
    flags = dict(j2=True, drag=True, gravity_gradient=True, drag_torque=True)
    flags.update(pert)
    return ModelParams(
        leader=Spacecraft(drag_area=2.0, cp_offset=(0.0, 0.01, -0.02), name="leader"),
        follower=Spacecraft(
            inertia=((0.06, 0.001, 0.0), (0.001, 0.05, 0.0), (0.0, 0.0, 0.012)),
            cp_offset=(0.01, -0.02, 0.03),
            name="follower",
        ),
        perturbations=Perturbations(**flags),
        leader_mode=leader_mode,
        leader_attitude=leader_attitude,
        force_frame=force_frame,
    )


def random_states(rng, n, p_scale=100.0, v_scale=0.1, w_scale=0.01):
    """n random states (n, 26): leader anywhere on an e = 0.2 orbit, random relative state."""
    X = np.zeros((n, 26))
    for i in range(n):
        el = Elements.from_perigee(6621e3, 0.2, np.deg2rad(10), *rng.uniform(0, 2 * np.pi, 3))
        X[i, 0:3], X[i, 3:6] = elements_to_eci(el)
    X[:, 6:10] = quat_normalize(rng.normal(size=(n, 4)))
    X[:, 10:13] = rng.normal(size=(n, 3)) * w_scale
    X[:, 13:16] = rng.normal(size=(n, 3)) * p_scale
    X[:, 16:19] = rng.normal(size=(n, 3)) * v_scale
    X[:, 19:23] = quat_normalize(rng.normal(size=(n, 4)))
    X[:, 23:26] = rng.normal(size=(n, 3)) * w_scale
    return X


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
