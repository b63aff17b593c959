"""The docking task's run-time-assurance shield (formation_env/dock/shield.py): the wrapper is
the core's shield bit for bit, rows are independent, a random policy breaks no constraint with
it (and does without it), the classical controller's safe commands pass untouched, the
projection is the nearest safe force, bad input raises the env's errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import formation_env  # noqa: F401  (registers the envs)
from agents.dock_controllers import DockingController
from formation_env.dock.config import dock_scenario
from formation_env.dock.shield import DockShield, filter_commands, project
from formation_env.dynamics import layout as L
from formation_env.task import docking as T

NEAR = {"start_range": [21.0, 30.0], "max_episode_steps": 200}
#: Starts just outside the corridor's reach, short episodes (the shield acts at once).
EDGE = {"start_range": [20.2, 20.6], "max_episode_steps": 60}
VIOLATION_NAMES = {"keep_out", "corridor", "speed"}


def _vec(n, **docking):
    return gym.make_vec("FormationDock6DOF-v0", num_envs=n, vectorization_mode="vector_entry_point",
                        docking=docking, autoreset_mode="SameStep")


def _first_episodes(env, seed, shield_info=False):
    """Fly every env of a vector env's first episode under uniform random actions (seeded):
    (terminations, steps, intervened steps)."""
    n = env.num_envs
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    alive = np.ones(n, dtype=bool)
    reasons = [""] * n
    steps = intervened = 0
    while alive.any():
        _, _, term, trunc, info = env.step(rng.uniform(-1.0, 1.0, (n, 6)))
        steps += int(alive.sum())
        done = (term | trunc) & alive
        final = info.get("final_info", {})
        if shield_info:
            flags = np.where(done, final.get("shield_intervened", False),
                             info.get("shield_intervened", False))
            intervened += int((flags & alive).sum())
        for i in np.flatnonzero(done):
            reasons[i] = final["termination"][i]
        alive &= ~done
    return reasons, steps, intervened


def _violations(reasons):
    return sum(bool(set(r.split("+")) & VIOLATION_NAMES) for r in reasons)


def test_wrapper_equals_core_shield_bit_for_bit():
    core = gym.make("FormationDock6DOF-v0", docking={**EDGE, "shield": True})
    wrapped = DockShield(gym.make("FormationDock6DOF-v0", docking=EDGE))
    total = episodes = 0
    for seed in range(20):
        if total > 0 and episodes >= 2:
            break
        episodes += 1
        o1, i1 = core.reset(seed=seed)
        o2, i2 = wrapped.reset(seed=seed)
        assert np.array_equal(o1, o2) and i1 == i2
        rng = np.random.default_rng(seed)
        for _ in range(60):
            a = rng.uniform(-1.0, 1.0, 6).astype(np.float32)
            r1 = core.step(a)
            r2 = wrapped.step(a)
            assert np.array_equal(r1[0], r2[0])
            assert r1[1:] == r2[1:]  # reward, terminated, truncated and info, exactly
            total += r1[4]["shield_intervened"]
            if r1[2] or r1[3]:
                break
        assert np.array_equal(core.unwrapped.batch.x, wrapped.unwrapped.batch.x)
    assert total > 0  # the shield acted: the comparison covers its changes


def test_wrapper_with_an_action_exponent_agrees_to_rounding():
    """With k = 2 not every applied command has an exact preimage under a -> a|a|: the
    wrapper's trajectory agrees with the core's to rounding, not bit for bit."""
    scenario = dock_scenario().to_dict()
    scenario["actuators"]["action_exponent"] = 2.0
    core = gym.make("FormationDock6DOF-v0", scenario=scenario, docking={**EDGE, "shield": True})
    wrapped = DockShield(gym.make("FormationDock6DOF-v0", scenario=scenario, docking=EDGE))
    total = 0
    for seed in range(3):
        core.reset(seed=seed)
        wrapped.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(60):
            a = rng.uniform(-1.0, 1.0, 6)
            r1, r2 = core.step(a), wrapped.step(a)
            assert r1[2:4] == r2[2:4] and r1[4]["shield_intervened"] == r2[4]["shield_intervened"]
            total += r1[4]["shield_intervened"]
            np.testing.assert_allclose(core.unwrapped.batch.x, wrapped.unwrapped.batch.x,
                                       rtol=1e-12, atol=1e-9)
            if r1[2] or r1[3]:
                break
    assert total > 0


def test_rows_are_independent():
    n = 24
    env = _vec(n, **EDGE)
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    b = env.unwrapped.batch
    for _ in range(60):  # until a few rows are unsafe
        u = b.applied(rng.uniform(-1.0, 1.0, (n, 6)))
        whole = filter_commands(b.x, b.port_state(), u, b.dp)
        if whole.intervened.sum() >= 3:
            break
        env.step(u)
    assert whole.intervened.sum() >= 3
    for i in range(n):
        x = b.x[i:i + 1].copy()
        one = filter_commands(x, b.port_state(x), u[i:i + 1].copy(), b.dp)
        for a, c in zip(whole, one, strict=True):
            assert np.array_equal(a[i:i + 1], c)


@pytest.mark.parametrize("target, n", [("lvlh", 128), ("tumbling", 48)])
def test_random_policy_breaks_no_constraint_with_the_shield(target, n):
    docking = {**NEAR, "target_attitude": target}
    without, _, _ = _first_episodes(_vec(n, **docking), seed=11)
    with_, steps, intervened = _first_episodes(_vec(n, **docking, shield=True), seed=11,
                                               shield_info=True)
    assert _violations(without) >= n // 10  # the test can fail: these episodes do break them
    assert _violations(with_) == 0, [r for r in with_ if r]
    assert 0 < intervened < 0.1 * steps


def test_the_classical_controllers_commands_pass_untouched():
    n = 16
    env = _vec(n, target_attitude="lvlh")
    b = env.unwrapped.batch
    ctrl = DockingController(env)
    env.reset(seed=3)
    alive = np.ones(n, dtype=bool)
    steps = changed = 0
    docked = np.zeros(n, dtype=bool)
    while alive.any():
        u = b.applied(ctrl.action(b))
        f = filter_commands(b.x, b.port_state(), u, b.dp)
        assert np.array_equal(f.applied[~f.intervened], u[~f.intervened])  # bit for bit
        assert np.array_equal(f.applied[:, 3:], u[:, 3:])  # torques never change
        steps += int(alive.sum())
        changed += int((f.intervened & alive).sum())
        _, _, term, trunc, info = env.step(f.applied)
        done = (term | trunc) & alive
        if done.any():
            docked[done] = info["final_info"]["is_success"][done]
        alive &= ~done
    assert docked.all()
    assert changed <= 0.01 * steps  # measured: 0 of about 9000 steps


def _project_brute(F_in, G, h, fm, k=20000, seed=0):
    """The nearest of k random feasible points and their pairwise midpoints (a bound)."""
    pts = np.random.default_rng(seed).uniform(-fm, fm, (k, 3))
    ok = (pts @ G.T <= h).all(1)
    return np.sqrt(((pts[ok] - F_in) ** 2).sum(1)).min() if ok.any() else None


def test_projection_is_the_nearest_feasible_force():
    rng = np.random.default_rng(1)
    fm = np.array([5.0, 5.0, 5.0])
    n = 200
    G = rng.normal(size=(n, 3, 3))
    G /= np.linalg.norm(G, axis=2, keepdims=True)
    h = rng.uniform(-3.0, 4.0, (n, 3))
    F_in = rng.uniform(-5.0, 5.0, (n, 3))
    F, feasible, safe = project(F_in, G, h, fm)
    checked = 0
    for i in range(n):
        best = _project_brute(F_in[i], G[i], h[i], fm, seed=i)
        if best is None:
            continue
        assert feasible[i]
        assert (G[i] @ F[i] <= h[i] + 1e-7).all() and (np.abs(F[i]) <= fm).all()
        assert np.linalg.norm(F[i] - F_in[i]) <= best + 1e-9
        if safe[i]:
            assert np.array_equal(F[i], F_in[i])
        checked += 1
    assert checked > 100 and (~safe).sum() > 50


def test_infeasible_rows_brake_along_the_barrier():
    env = gym.make("FormationDock6DOF-v0", docking=NEAR)
    env.reset(seed=0)
    b = env.unwrapped.batch
    x = b.x.copy()
    ps = b.port_state(x)
    # outside the corridor, 0.2 m outside its sphere, closing at 0.5 m/s: no force can stop it
    side = np.array([1.0, 0.0, 0.0])
    x[0, L.P] += side * 20.2 - ps.delta[0]
    x[0, L.V] = -0.5 * side
    ps = b.port_state(x)
    assert ps.range[0] > 20.0 and not T.inside_corridor(ps.delta, b.dp.geometry)[0]
    f = filter_commands(x, ps, np.zeros((1, 6)), b.dp)
    assert f.intervened[0] and f.infeasible[0]
    assert np.array_equal(np.abs(f.applied[0, :3]), np.ones(3))  # the whole box
    accel = T.mv(ps.R_r, f.applied[:, :3])[0]
    assert accel @ side > 0.0  # pushes away from the port


def test_bad_input_raises_the_envs_errors():
    wrapped = DockShield(gym.make("FormationDock6DOF-v0", docking=NEAR))
    with pytest.raises((RuntimeError, gym.error.ResetNeeded), match="reset"):
        wrapped.step(np.zeros(6))
    wrapped.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        wrapped.step(np.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        wrapped.step(np.array([np.nan, 0, 0, 0, 0, 0]))
    core = gym.make("FormationDock6DOF-v0", docking={**NEAR, "shield": True})
    core.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        core.step(np.array([0, np.inf, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="already shields"):
        DockShield(gym.make("FormationDock6DOF-v0", docking={"shield": True}))
    with pytest.raises(TypeError, match="FormationDock6DOF"):
        DockShield(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="shield_braking"):
        gym.make("FormationDock6DOF-v0", docking={"shield_braking": 1.5})
