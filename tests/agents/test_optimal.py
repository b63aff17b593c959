"""The fuel floor (agents.optimal) and the MPC baseline (agents.mpc).

The LTV model is checked against the Clohessy-Wiltshire closed form without the solver; the
convex programs need the ``opt`` extra (cvxpy, clarabel) and skip without it. Horizons are
short (a few hundred steps, a near target) so that every test takes seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from agents import optimal
from formation_env.config import make_config
from formation_env.dynamics import layout as L

#: A short task: 300 steps, the target 16 m from the start, held over the last 60 s.
SHORT_TASK = {"target_position": [10.0, 0.0, 5.0], "success_hold_time": 60.0}
SHORT_STEPS = 300


def _needs_solver():
    pytest.importorskip("cvxpy")
    pytest.importorskip("clarabel")


def _circular(r=6500e3):
    return make_config("default", orbit={"eccentricity": 0.0, "perigee_radius": r},
                       perturbations={"j2": False, "drag": False})


def cw_transition(n, t):
    """Clohessy-Wiltshire state transition (6, 6) over t [s] for x = [p; v] (x radial,
    y along-track, z orbit normal), mean motion n [rad/s]."""
    c, s = math.cos(n * t), math.sin(n * t)
    return np.array([
        [4 - 3 * c, 0, 0, s / n, 2 * (1 - c) / n, 0],
        [6 * (s - n * t), 1, 0, -2 * (1 - c) / n, (4 * s - 3 * n * t) / n, 0],
        [0, 0, c, 0, 0, s / n],
        [3 * n * s, 0, 0, c, 2 * s, 0],
        [-6 * n * (1 - c), 0, 0, -2 * s, 4 * c - 3, 0],
        [0, 0, -n * s, 0, 0, c],
    ])


def cw_input(n, dt, mass):
    """Zero-order-hold input matrix (6, 3) of a force [N] over dt: the integral of
    Phi(dt - tau) [0; I / m] (Gauss-Legendre, exact to rounding for this smooth integrand)."""
    x, w = np.polynomial.legendre.leggauss(20)
    tau = 0.5 * dt * (x + 1.0)
    Bc = np.vstack([np.zeros((3, 3)), np.eye(3) / mass])
    return sum(wi * 0.5 * dt * cw_transition(n, dt - ti) @ Bc for ti, wi in zip(tau, w))


def test_expm_batch_matches_scipy():
    rng = np.random.default_rng(0)
    for scale in (0.1, 1.0, 5.0):
        M = rng.normal(size=(20, 10, 10)) * scale
        ref = np.stack([scipy.linalg.expm(m) for m in M])
        assert np.max(np.abs(optimal.expm_batch(M) - ref)) <= 1e-12 * max(1.0, np.abs(ref).max())


def test_ltv_model_is_clohessy_wiltshire_on_a_circular_orbit():
    cfg = _circular()
    x0, _ = optimal.episode_start(cfg, 0)
    model = optimal.model_for(cfg, x0, 40)
    mu, r = cfg.scenario.model_params().mu, 6500e3
    n = math.sqrt(mu / r**3)
    dt = cfg.scenario.dt
    Phi, Gam = cw_transition(n, dt), cw_input(n, dt, 100.0)
    # c_k is zero in exact arithmetic; in floats it is the rounding of the difference of two
    # ~9.4 m/s^2 gravity accelerations (mu / r^2) integrated over dt, growing along the
    # horizon (measured 5.8e-15 at k = 39, under 3 ulps of mu / r^2 times dt): 64 such ulps
    c_tol = 64 * np.finfo(float).eps * mu / r**2 * dt
    for k in (0, 17, 39):
        assert np.max(np.abs(model.A[k] - Phi)) < 1e-10
        assert np.max(np.abs(model.B[k] - Gam)) < 1e-12
        assert np.max(np.abs(model.c[k])) < c_tol
    # and over a long interval, composed step by step
    A40, _, _ = model.blocks([40])
    assert np.max(np.abs(A40[0] - cw_transition(n, 40.0))) < 1e-8


def test_ltv_model_predicts_the_nonlinear_env():
    """J2 and drag on, e = 0.2: the linear prediction under a force sequence stays within
    millimetres of the nonlinear env (RK4 of the full model) over 300 s."""
    import gymnasium as gym

    import formation_env  # noqa: F401

    cfg = make_config("default")
    env = gym.make("Formation6DOF-v0", scenario=cfg)
    env.reset(seed=3)
    x0 = env.unwrapped.state
    model = optimal.model_for(cfg, x0, 300)
    rng = np.random.default_rng(1)
    forces = np.repeat(rng.uniform(-0.5, 0.5, (30, 3)), 10, axis=0)
    pred = model.propagate(x0[L.P.start:L.V.stop], forces)
    real = [x0[L.P.start:L.V.stop]]
    for f in forces:
        _, _, _, _, info = env.step(np.r_[f / 0.5, np.zeros(3)])
        real.append(info["state"][L.P.start:L.V.stop])
    err = np.abs(np.array(real) - pred)
    assert err[:, :3].max() < 5e-3 and err[:, 3:].max() < 5e-5, err.max(0)


def test_floor_matches_the_clohessy_wiltshire_closed_form():
    """Out-of-plane relocation by z_f between rest states (an along-track offset is a CW
    equilibrium) in T >= pi / (2 n): one impulse of n z_f at T - pi / (2 n), the
    minimum, since each impulse moves the (z, z_dot / n) phase point by |dv| / n and the free
    motion only rotates it. The 1 s zero-order hold loses a fraction (n tau)^2 / 24 ~ 1e-5."""
    _needs_solver()
    cfg = _circular()
    x0, _ = optimal.episode_start(cfg, 0)
    N, z_f = 1400, 20.0
    model = optimal.model_for(cfg, x0, N)
    n = math.sqrt(cfg.scenario.model_params().mu / 6500e3**3)
    assert N > math.pi / (2 * n)
    tr = optimal.Transfer(x0=np.array([0, -10.0, 0, 0, 0, 0]), p_d=np.array([0, -10.0, z_f]),
                          n_steps=N, hold_steps=1, tol_p=1e-6, tol_v=1e-9,
                          max_force=np.full(3, 0.5))
    sol = optimal.solve_transfer(model, tr)
    assert sol.ok, sol.status
    closed = n * z_f
    assert closed * (1 - 1e-5) <= sol.delta_v <= closed * (1 + 1e-4), (sol.delta_v, closed)
    # a single burn, a quarter period before the end: contiguous steps delivering the impulse
    # m n z_f at up to F_max, so at most ceil(m n z_f / F_max) steps plus a partial one at
    # each end (measured 6 steps, the bound 7)
    burn = np.flatnonzero(np.linalg.norm(sol.forces, axis=1) > 1e-3)
    t_star = N - math.pi / (2 * n)
    assert abs(burn.mean() - t_star) < 5 and np.all(np.diff(burn) == 1), burn
    assert len(burn) <= math.ceil(model.mass * closed / tr.max_force[2]) + 2, burn
    assert np.abs(sol.forces[:, :2]).max() < 1e-5


def _short():
    cfg = make_config("default", task=SHORT_TASK)
    x0, target = optimal.episode_start(cfg, 5)
    model = optimal.model_for(cfg, x0, SHORT_STEPS)
    return cfg, x0, target, model, optimal.Transfer.from_config(cfg, x0, target, SHORT_STEPS)


def test_floor_converges_as_the_control_discretisation_is_refined():
    """Nested zero-order holds (20, 10, 5, 1 steps): each is a subset of the next, so the
    floor never rises, and the gaps to the 1 s floor shrink."""
    _needs_solver()
    *_, model, tr = _short()
    dv = {b: optimal.solve_transfer(model, tr, block=b).delta_v for b in (20, 10, 5, 1)}
    assert all(np.isfinite(v) for v in dv.values()), dv
    assert dv[20] >= dv[10] - 1e-7 >= dv[5] - 2e-7 >= dv[1] - 3e-7, dv
    gap = {b: dv[b] / dv[1] - 1 for b in (20, 10, 5)}
    # convergence is the ordering gap5 <= gap20; the bound only says the 5 s hold is close
    # (measured 0.0051)
    assert gap[5] <= gap[20] and gap[5] < 0.02, gap


def test_direct_clarabel_form_equals_the_cvxpy_model():
    _needs_solver()
    *_, model, tr = _short()
    lengths = np.r_[np.ones(20, int), np.full(28, 10)]
    A, B, c = model.blocks(lengths)
    nodes = optimal.hold_nodes_of(np.r_[0, np.cumsum(lengths)], SHORT_STEPS, tr.hold_steps,
                                  lead=True)
    for soft in (None, 1.0):
        a, b = (optimal.solve_blocks(A, B, c, tr.x0, lengths, 1.0, 100.0, tr.p_d, nodes, 0.7,
                                     0.007, tr.max_force, soft_weight=soft, backend=be)
                for be in ("cvxpy", "clarabel"))
        assert a.ok and b.ok
        assert abs(a.delta_v - b.delta_v) < 1e-6 * a.delta_v
        assert np.max(np.abs(a.states - b.states)) < 1e-3


def test_open_loop_floor_lands_in_the_nonlinear_env():
    """The optimal forces, open loop in the env with J2 and drag on (attitude by PD+): they
    sit on the ball's boundary, so they land within 1e-5 m and 1e-6 m/s of the tolerances;
    with a 1 % margin the env counts the episode a success, at under 1 % more delta-v."""
    _needs_solver()
    cfg, _, _, model, tr = _short()
    sol = optimal.solve_transfer(model, tr)
    out = optimal.replay(cfg, 5, sol.forces)
    assert abs(out["delta_v"] - sol.delta_v) < 1e-6
    assert out["max_position_error"] < cfg.task.success_position + 1e-5, out
    assert out["max_speed"] < cfg.task.success_velocity + 1e-6, out
    safe = optimal.solve_transfer(model, tr, tol_scale=0.99)
    out = optimal.replay(cfg, 5, safe.forces)
    assert out["success"], out
    assert safe.delta_v < 1.01 * sol.delta_v


def test_episode_floor_is_cached(tmp_path):
    _needs_solver()
    cfg = make_config("default", task=SHORT_TASK)
    a = optimal.episode_floor(cfg, 7, n_steps=SHORT_STEPS, cache=tmp_path)
    b = optimal.episode_floor(cfg, 7, n_steps=SHORT_STEPS, cache=tmp_path)
    assert not a["cached"] and b["cached"] and a["delta_v"] == pytest.approx(b["delta_v"])
    assert len(list(tmp_path.rglob("seed_7.json"))) == 1
    # a start that is not the seed's is solved again
    x0, target = optimal.episode_start(cfg, 8)
    c = optimal.episode_floor(cfg, 7, x0, target, n_steps=SHORT_STEPS, cache=tmp_path)
    assert not c["cached"]
    # too short an episode: no floor, no solve
    d = optimal.episode_floor(cfg, 7, n_steps=50, cache=tmp_path)
    assert math.isnan(d["delta_v"]) and d["status"].startswith("infeasible")


def test_floor_cache_key_ignores_what_cannot_change_the_floor():
    """The floor is in physical forces: the action map's exponent (and the torque limit, the
    attitude tolerances, the episode-end radii) do not enter it, the force limit does."""
    base = make_config("default")
    key = optimal.config_key(base, SHORT_STEPS)
    same = [make_config("default", actuators={"action_exponent": 3.0}),
            make_config("default", actuators={"max_torque": 2e-4}),
            make_config("default", task={"success_attitude_deg": 2.0, "keep_out_radius": 3.0})]
    assert all(optimal.config_key(c, SHORT_STEPS) == key for c in same)
    differ = [make_config("default", actuators={"max_force": 0.25}),
              make_config("default", task={"success_velocity": 0.02}),
              make_config("default", perturbations={"j3": True}),
              make_config("default", dt=2.0)]
    keys = {optimal.config_key(c, SHORT_STEPS) for c in differ}
    assert len(keys) == len(differ) and key not in keys
    assert optimal.config_key(base, SHORT_STEPS + 1) != key


def test_mpc_evaluates_near_the_floor(tmp_path):
    """``python -m agents.evaluate mpc`` on two short episodes: success, and the floor ratio in
    the summary and evaluation.yml."""
    _needs_solver()
    import yaml

    from agents.evaluate import main

    s = main(["mpc", "-n", "2", "--seed", "5", "--no-plots", "-o", str(tmp_path / "out"),
              "--floor-cache", str(tmp_path / "floors"), "--env-kwargs",
              f"max_episode_steps:{SHORT_STEPS}",
              "task:{target_position: [10.0, 0.0, 5.0], success_hold_time: 60.0}"])
    assert s["success_rate"] == 1.0, s
    assert 1.0 - 1e-3 <= s["delta_v_floor_ratio"] <= 1.3, s
    data = yaml.safe_load((tmp_path / "out" / "evaluation.yml").read_text())
    assert data["summary"]["delta_v_floor_ratio"] == pytest.approx(s["delta_v_floor_ratio"])
    assert all(e["delta_v_floor"] > 0 for e in data["episodes"])


def test_replay_applies_the_same_forces_whatever_the_action_exponent():
    """replay goes through the env's inverse action map: under the cubic map (k = 3) the same
    forces fly the same episode (it used to divide by the limit only, right for k = 1 alone)."""
    forces = np.tile([0.02, -0.01, 0.005], (40, 1))
    out = {k: optimal.replay(make_config(actuators={"action_exponent": k}), 3, forces)
           for k in (1.0, 3.0)}
    assert out[1.0]["delta_v"] > 0.0
    np.testing.assert_allclose(out[3.0]["delta_v"], out[1.0]["delta_v"], rtol=1e-9)
    np.testing.assert_allclose(out[3.0]["position_error"], out[1.0]["position_error"],
                               rtol=1e-9, atol=1e-9)
