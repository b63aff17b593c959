"""formation_env.task: each formula defined once, and every copy held to it (issue 23)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_env import config as C
from formation_env import core
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_conj, quat_mul
from formation_env.dynamics.orbit import Elements, eci_to_elements, elements_to_eci, orbital_phase
from formation_env.multi import formation as multi
from formation_env.task import (
    arrival_steps,
    guidance_command,
    guidance_error,
    guidance_gain,
    guidance_gains,
    hold_steps,
    step_count,
    terminal_penalties,
    terminal_penalty,
)

RNG = np.random.default_rng(23)


def _gain(gain, limit, size):  # the law as written in the docs: -sat(k e, m) = -g' e
    return limit / size if gain * size > limit else gain


def test_guidance_gain_and_its_ufunc():
    sizes = np.r_[0.0, RNG.uniform(0.0, 30.0, 200), 7.5]
    for k, m in ((0.04, 0.3), (0.08, 0.03)):
        one = [guidance_gain(k, m, float(s)) for s in sizes]
        assert one == [_gain(k, m, float(s)) for s in sizes]
        np.testing.assert_array_equal(guidance_gains(k, m, sizes), one)
        e = RNG.normal(size=(len(sizes), 3)) * sizes[:, None]
        cmd = guidance_command(e, k, m)
        assert np.all(np.linalg.norm(cmd, axis=1) <= m * (1 + 1e-12))
        gains = guidance_gains(k, m, np.linalg.norm(e, axis=1))
        np.testing.assert_array_equal(cmd, -gains[:, None] * e)
        v = RNG.normal(size=3)
        got = guidance_error(tuple(v), k, m, tuple(e[3]), float(np.linalg.norm(e[3])))
        np.testing.assert_array_equal(got, v - cmd[3])


def test_hold_and_arrival_steps():
    assert hold_steps(300.0, 1.0) == 300 and hold_steps(0.5, 1.0) == 1
    assert hold_steps(0.0, 1.0) == 1 and hold_steps(3.0, 0.1) == 30  # 3 / 0.1 = 30.000000000000004
    assert arrival_steps(0.0, 1.0) == 0 and arrival_steps(600.0, 1.0) == 600
    assert step_count(3.0, 0.1) == 30 and step_count(0.0, 1.0) == 0
    cfg = C.make_config(task={"success_hold_time": 120.0, "arrival_time": 300.0})
    params = core.make_params(cfg)
    assert params.coef[core.K.HOLD_STEPS] == hold_steps(120.0, cfg.scenario.dt)
    assert params.coef[core.K.ARRIVAL] == arrival_steps(300.0, cfg.scenario.dt)


def test_terminal_penalty_and_its_ufunc():
    r = np.r_[RNG.normal(size=50), 0.0, -0.0, 1.0]
    one = [terminal_penalty(float(x), 1.5, 0.99) for x in r]
    assert one == [(min(float(x), 0.0) - 1.5) / (1.0 - 0.99) for x in r]
    np.testing.assert_array_equal(terminal_penalties(r, 1.5, 0.99), one)
    coef = core.make_params(C.make_config()).coef
    np.testing.assert_array_equal(
        multi.terminal_penalty(r, coef),
        [terminal_penalty(float(x), coef[core.K.R_MAX], coef[core.K.GAMMA]) for x in r])


def test_multi_guidance_error_is_the_task_law():
    coef = core.make_params(C.make_config()).coef
    x = np.zeros((40, 26))
    x[:, L.P] = RNG.normal(size=(40, 3)) * RNG.uniform(0, 30, (40, 1))
    x[:, L.V] = RNG.normal(size=(40, 3)) * 0.1
    x[0, L.P] = 0.0
    target = np.zeros((40, 3))
    got = multi.guidance_error(x, target, coef)
    for i in range(40):
        e = x[i, L.P]
        want = guidance_error(tuple(x[i, L.V]), coef[core.K.K_P], coef[core.K.V_MAX], tuple(e),
                              math.sqrt(float(e @ e)))
        np.testing.assert_array_equal(got[i], want)


def test_orbital_phase_is_the_true_anomaly():
    for e in (0.0, 1e-3, 0.1, 0.6):
        for nu in RNG.uniform(0.0, 2 * np.pi, 5):
            el = Elements(a=7.0e6 / (1 - e), e=e, i=0.9, raan=0.3, argp=1.1, nu=float(nu))
            r, v = elements_to_eci(el)
            c, s = orbital_phase(*r, *v, 3.986004418e14)
            if e == 0.0:
                assert (c, s) == (1.0, 0.0)
                continue
            got = eci_to_elements(r, v, 3.986004418e14).nu
            assert math.atan2(s, c) % (2 * np.pi) == pytest.approx(got, abs=1e-9)
            assert c * c + s * s == pytest.approx(1.0, abs=1e-12)


def _rotvec_errors(ag, dg):
    """(e_p, phi, theta) of poses ag against dg (n, 7), as the core defines them."""
    q = quat_mul(quat_conj(dg[:, 3:]), ag[:, 3:])
    q = q * np.where(q[:, :1] < 0.0, -1.0, 1.0)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    s = np.linalg.norm(q[:, 1:], axis=1)
    theta = 2.0 * np.arctan2(s, q[:, 0])
    return ag[:, :3] - dg[:, :3], q[:, 1:] * (theta / s)[:, None], theta


def test_torch_goal_extractor_guidance_equals_the_task_law():
    """agents.goal's torch copy of the guidance law against formation_env.task.guidance, in
    float64 on random poses (saturated and not)."""
    th = pytest.importorskip("torch")
    spaces = pytest.importorskip("gymnasium").spaces
    from agents.goal import GoalFeaturesExtractor

    n, obs_dim = 400, 12
    space = spaces.Dict({
        "observation": spaces.Box(-np.inf, np.inf, (obs_dim,)),
        "achieved_goal": spaces.Box(-np.inf, np.inf, (7,)),
        "desired_goal": spaces.Box(-np.inf, np.inf, (7,)),
    })
    ext = GoalFeaturesExtractor(space, clip=1e12).double()
    rc = C.RewardConfig()
    oc = C.ObservationConfig()
    o = RNG.normal(size=(n, obs_dim))
    dg = np.c_[RNG.normal(size=(n, 3)) * 20.0, RNG.normal(size=(n, 4))]
    dg[:, 3:] /= np.linalg.norm(dg[:, 3:], axis=1, keepdims=True)
    # achieved: the target displaced by errors of 0 .. 30 m and 0 .. 1 rad
    ag = dg.copy()
    ag[:, :3] += RNG.normal(size=(n, 3)) * RNG.uniform(0.0, 15.0, (n, 1))
    half = RNG.uniform(0.0, 0.5, (n, 1))
    axis = RNG.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    ag[:, 3:] = quat_mul(dg[:, 3:], np.c_[np.cos(half), np.sin(half) * axis])
    with th.no_grad():
        f = ext({"observation": th.tensor(o), "achieved_goal": th.tensor(ag),
                 "desired_goal": th.tensor(dg)}).numpy()
    # the extractor keeps its constants as float32 buffers (.double() widens the rounded values)
    k_p, v_max, k_q, w_max, s_v, s_w = (float(np.float32(x)) for x in (
        rc.guidance_position_gain, rc.guidance_max_speed, rc.guidance_attitude_gain,
        rc.guidance_max_rate, oc.velocity_scale, oc.rate_scale))
    g = f[:, obs_dim + 13:obs_dim + 19] * np.r_[[s_v] * 3, [s_w] * 3]
    e, phi, theta = _rotvec_errors(ag, dg)
    v, w = o[:, :3] * s_v, o[:, 3:6] * s_w
    want = np.array([
        guidance_error(tuple(v[i]), k_p, v_max, tuple(e[i]), float(np.linalg.norm(e[i])))
        + guidance_error(tuple(w[i]), k_q, w_max, tuple(phi[i]), float(theta[i]))
        for i in range(n)])
    # both branches of each law, each with a handful of the samples (at least 5 %, 20 of 400)
    for saturated in (k_p * np.linalg.norm(e, axis=1) > v_max, k_q * theta > w_max):
        assert 0.05 <= saturated.mean() <= 0.95
    scale = np.abs(np.c_[v, w]) + np.abs(want - np.c_[v, w])
    assert np.all(np.abs(g - want) <= 1e-12 * scale)
