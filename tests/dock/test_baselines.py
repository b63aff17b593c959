"""The docking baselines (issue 24 part 4): the classical controller, the MPC and the fuel
floor on held-target episodes (env seeds 100000+)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("cvxpy")

from agents.dock_controllers import DockingController
from agents.dock_fuel import dock_model, episode_floor, floor_at
from agents.dock_mpc import DockMPC
from formation_env.dock.envs import FormationDock6DOFEnv
from formation_env.task import docking as T

VIOLATIONS = ("keep_out", "corridor", "speed")
#: The episode the MPC and the floor are checked on (a short one: about 570 steps).
SEED = 100004


def run(env, ctl, seed):
    """(final info, steps) of one episode."""
    obs, _ = env.reset(seed=seed)
    ctl.reset()
    steps = 0
    while True:
        action, _ = ctl.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        steps += 1
        if term or trunc:
            return info, steps


def violated(info) -> bool:
    return any(v in info["termination"].split("+") for v in VIOLATIONS)


@pytest.fixture(scope="module")
def env():
    return FormationDock6DOFEnv()


@pytest.fixture(scope="module")
def classical(env):
    ctl = DockingController(env)
    return {seed: run(env, ctl, seed) for seed in range(100000, 100005)}


@pytest.fixture(scope="module")
def mpc(env):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # cvxpy's "may be inaccurate"
        return run(env, DockMPC(env), SEED)


@pytest.fixture(scope="module")
def floor(env, classical, mpc):
    env.reset(seed=SEED)
    x0 = env.batch.x[0].copy()
    dp = env.batch.dp
    model = dock_model(x0, dp, dp.limit + 1)
    arrivals = sorted({classical[SEED][1], mpc[1]})
    at = {n: floor_at(model, x0, n, dp) for n in arrivals}
    best, grid, _ = episode_floor(x0, dp, points=2, model=model)
    return x0, dp, model, at, best, grid


def test_classical_docks_without_violations(classical):
    docked = [info["is_success"] for info, _ in classical.values()]
    assert sum(docked) >= 4
    assert not any(violated(info) for info, _ in classical.values())


def test_mpc_docks_without_violations(mpc):
    info, steps = mpc
    assert info["is_success"], info
    assert not violated(info)
    assert steps < 2000


def test_floor_below_both_controllers(classical, mpc, floor):
    _, _, _, at, best, grid = floor
    for info, steps in (classical[SEED], mpc):
        f = at[steps]  # the floor of the controller's own arrival step
        assert f.ok and 0.0 < f.delta_v < info["delta_v"]
        assert best.delta_v < info["delta_v"]
    assert all(g.ok for g in grid)
    assert best.delta_v == min(g.delta_v for g in grid)


def test_floor_solution_satisfies_its_constraints(floor):
    x0, dp, model, at, best, _ = floor
    g = dp.geometry
    for f in [best, *at.values()]:
        n = f.n_arrive
        # dynamics: the forces, propagated on the model, give the returned states
        X = model.ltv.propagate(x0[13:19], f.forces)
        assert np.allclose(X, f.states, atol=1e-4)
        assert np.all(np.linalg.norm(f.forces, axis=1) <= math.sqrt(3) * dp.scale[0] + 1e-6)
        # the range bounds, and the corridor SOC at the nodes it binds
        assert np.all(T.norm(f.delta[:n]) <= f.rho + 1e-5)
        c = np.flatnonzero(f.corridor)
        assert len(c) > 10 and c[-1] == n - 1
        d = f.delta[c]
        s = d @ g.a_t
        lateral = T.norm(d - s[:, None] * g.a_t)
        assert np.all(s >= -f.eps - 1e-6)
        assert np.all(lateral <= g.gate_lateral + f.eps / math.cos(math.atan(g.tan_c))
                      + g.tan_c * s + 1e-5)
        # the crossing of the port face between the last two nodes
        assert f.delta[n - 1] @ g.a_t >= -f.eps - 1e-6 and f.delta[n] @ g.a_t <= f.eps + 1e-6


@pytest.mark.parametrize("mode", ["inertial", "tumbling"])
def test_classical_controller_docks_a_turning_target(mode):
    """The port's motion fed forward: the controller docks on a target turning at 2 deg/s
    (tumbling, about a random axis) and on an inertially fixed one, without a violation."""
    env = FormationDock6DOFEnv(docking={"target_attitude": mode})
    info, _ = run(env, DockingController(env), 100001)
    assert info["is_success"] and not violated(info), info["termination"]
    assert info["contact_lateral"] <= 0.05 and 0.01 <= info["contact_speed"] <= 0.05
