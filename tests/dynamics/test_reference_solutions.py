"""The model against closed forms, conserved quantities, and its own adaptive reference."""

import numpy as np
import pytest

from formation_env.constants import MU_EARTH
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import (
    quat_angle,
    quat_conj,
    quat_mul,
    quat_normalize,
    quat_to_dcm,
)
from formation_env.dynamics.orbit import Elements
from formation_env.dynamics.params import ModelParams, Perturbations
from formation_env.dynamics.state import follower_inertial, state_from_elements
from formation_env.simulation import seed_scenario, simulate

NONE = Perturbations(j2=False, drag=False, gravity_gradient=False, drag_torque=False)


def clohessy_wiltshire(t, n, p0, v0):
    """Closed-form CW relative position (x radial, y along-track, z normal)."""
    x, y, z = p0
    xd, yd, zd = v0
    c, s = np.cos(n * t), np.sin(n * t)
    return np.stack(
        [
            (4 - 3 * c) * x + s / n * xd + 2 / n * (1 - c) * yd,
            6 * (s - n * t) * x + y - 2 / n * (1 - c) * xd + (4 * s - 3 * n * t) / n * yd,
            z * c + zd / n * s,
        ],
        -1,
    )


def test_tends_to_clohessy_wiltshire_with_error_quadratic_in_separation():
    a = 7000e3
    n = np.sqrt(MU_EARTH / a**3)
    params = ModelParams(leader_mode="controlled", perturbations=NONE)
    t = np.linspace(0.0, 2 * np.pi / n, 201)
    errors = []
    scales = (10.0, 20.0, 40.0)
    for s in scales:
        p0 = np.array([1.0, 2.0, -1.5]) * s
        v0 = np.array([1e-3, -2 * n, 0.5e-3]) * s
        x0 = state_from_elements(Elements(a, 0.0, 0.3), p0, v0)
        traj = simulate(params, x0, t, method="adaptive", rtol=1e-12)
        errors.append(np.abs(traj.p - clohessy_wiltshire(t, n, p0, v0)).max())
    errors = np.array(errors)
    # nonlinear terms: a few mm at 20 m over an orbit, and four times that at twice the distance
    assert errors[0] < 1e-2 * scales[0]
    np.testing.assert_allclose(errors[1:] / errors[:-1], 4.0, rtol=0.02)


def _torque_free_setup():
    params, x0 = seed_scenario(
        "free", leader_attitude="inertial", perturbations=Perturbations(gravity_gradient=False)
    )
    x0 = x0.copy()
    x0[L.W_R] = [0.03, -0.02, 0.05]
    x0[L.Q_R] = quat_normalize([1.0, 0.2, 0.3, 0.4])
    return params, x0


@pytest.mark.parametrize(("method", "tol"), [("adaptive", 1e-9), ("rk4", 1e-7)])
def test_torque_free_rigid_body_conserves_energy_and_momentum(method, tol):
    """Leader held inertially: w_r is the follower's inertial rate, R(q_r) maps to fixed axes."""
    params, x0 = _torque_free_setup()
    traj = simulate(params, x0, np.arange(0.0, 2001.0, 1.0), method=method)
    J = params.follower.inertia_matrix
    energy = 0.5 * np.einsum("ni,ij,nj->n", traj.w, J, traj.w)
    momentum = np.einsum("nij,jk,nk->ni", quat_to_dcm(traj.q), J, traj.w)
    assert np.abs(energy / energy[0] - 1).max() < tol
    assert np.abs(momentum - momentum[0]).max() / np.linalg.norm(momentum[0]) < tol
    assert np.abs(np.linalg.norm(traj.q, axis=1) - 1).max() < 1e-10
    # and the body really tumbles (otherwise the test says little)
    assert np.ptp(traj.w, axis=0).max() > 0.01


@pytest.mark.parametrize("leader_mode", ["controlled", "free"])
@pytest.mark.parametrize("attitude", ["lvlh", "rigid"])
def test_rk4_at_the_control_step_matches_the_adaptive_reference(leader_mode, attitude):
    """The env's integrator (1 s step, 2 RK4 substeps) over 2000 s with thrust, torques and a
    tumbling follower: stated bound 1e-4 m, 1e-7 m/s, 2e-5 rad, 1e-6 rad/s."""
    params, x0 = seed_scenario(
        leader_mode, leader_attitude=attitude, perturbations=Perturbations(drag_torque=False)
    )
    x0 = x0.copy()
    x0[L.W_R] = [0.02, -0.01, 0.05]
    x0[L.W_L] = [0.001, 0.002, 0.01]
    force, torque = [0.05, -0.02, 0.01], [2e-6, -1e-6, 5e-8]
    t = np.arange(0.0, 2001.0, 1.0)
    ref = simulate(params, x0, t, force, torque, method="adaptive")
    fixed = simulate(params, x0, t, force, torque, method="rk4", substeps=2)
    assert np.abs(fixed.p - ref.p).max() < 1e-4
    assert np.abs(fixed.v - ref.v).max() < 1e-7
    assert quat_angle(quat_mul(quat_conj(ref.q), fixed.q)).max() < 2e-5
    assert np.abs(fixed.w - ref.w).max() < 1e-6
    # one substep is measurably worse on the attitude: the bound is not vacuous
    coarse = simulate(params, x0, t, force, torque, method="rk4", substeps=1)
    assert quat_angle(quat_mul(quat_conj(ref.q), coarse.q)).max() > 2e-5


def test_unperturbed_relative_motion_is_periodic_not_constant():
    """docs/model.md, correction 21: 10 m along-track on e = 0.2 is not an equilibrium; after
    one period it returns."""
    params, x0 = seed_scenario("controlled", perturbations=NONE)
    period = 2 * np.pi * np.sqrt((8276.25e3) ** 3 / MU_EARTH)
    t = np.linspace(0.0, period, 2001)
    traj = simulate(params, x0, t, method="adaptive", rtol=1e-12)
    assert np.ptp(traj.p[:, 0]) > 1.0  # it moves by metres...
    np.testing.assert_allclose(traj.p[-1], traj.p[0], atol=1e-3)  # ...and comes back,
    # save a drift set by the two orbits' periods: the follower starts sqrt(r^2 + 10^2) from
    # the Earth's centre with the leader's speed, so its period is longer by dT
    f = follower_inertial(x0, params.pack())
    a_f = 1.0 / (2.0 / np.linalg.norm(f["r"]) - f["v"] @ f["v"].T / MU_EARTH)
    d_period = 2 * np.pi * (np.sqrt(a_f.item() ** 3 / MU_EARTH)) - period
    expected = -np.linalg.norm(x0[L.V_L]) * d_period
    assert np.isclose(traj.p[-1, 1] - traj.p[0, 1], expected, rtol=0.05)
