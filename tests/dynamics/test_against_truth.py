"""The LVLH model against the independent inertial truth (tests/dynamics/truth.py).

Both spacecraft are set up in ECI; the model's relative state is formed from them by the
package, the truth propagates them in ECI and forms the relative state with its own code. Over
2000 s on the seed's e = 0.2 orbit the two must agree within 1 mm and 1e-6 rad, in both leader
modes, with J2, drag, gravity-gradient and drag torques, a constant thrust and torque, and a
tumbling follower (measured on AMD EPYC: 1.5e-9 m, 4.3e-11 rad with the adaptive method's attitude
tolerances at 0.01 x rtol; 2.9e-9 m, 2.2e-9 rad before; docs/model.md, "Validation").

With drag, the adaptive reference restarts at the density table's band edges; the tests below
show it is then more accurate than the env's RK4 against the truth, as a reference should be.
The last one checks the gravity-gradient figures docs/physics.md and ``formation_env.paper`` give.
"""

from dataclasses import replace

import numpy as np
import pytest

from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_normalize
from formation_env.dynamics.integrators import density_bodies, solve_adaptive
from formation_env.dynamics.orbit import Elements, elements_to_eci
from formation_env.dynamics.params import Perturbations
from formation_env.dynamics.state import follower_inertial, relative_from_inertial
from formation_env.paper import gravity_gradient_effect
from formation_env.simulation import SEED_ORBIT, seed_scenario, simulate

from . import truth
from .conftest import full_params

T = np.arange(0.0, 2001.0, 10.0)
CASES = [
    ("controlled", "lvlh", "lvlh"),
    ("controlled", "rigid", "body"),
    ("free", "lvlh", "body"),
    ("free", "rigid", "lvlh"),
    ("free", "inertial", "lvlh"),
]


def _inertial_setup(leader_mode, leader_attitude):
    el = Elements.from_perigee(6621e3, 0.2, np.deg2rad(10.0), raan=0.4, argp=1.1, nu=0.3)
    r_l, v_l = elements_to_eci(el)
    B = truth.lvlh_basis(r_l, v_l)
    # follower ~ [30, -80, 20] m away in LVLH, drifting a few cm/s, its own attitude and tumble
    dr = B @ np.array([30.0, -80.0, 20.0])
    orbit_rate = np.cross(r_l, v_l) / (r_l @ r_l)
    r_f = r_l + dr
    v_f = v_l + np.cross(orbit_rate, dr) + B @ np.array([0.02, -0.01, 0.03])
    q_if = quat_normalize(np.array([0.9, 0.1, -0.3, 0.2]))
    w_f = np.array([0.02, -0.01, 0.05])
    if leader_attitude == "lvlh":
        q_il = truth.dcm_to_quat(B)
        w_l = truth.lvlh_rate(r_l, v_l, None)[0] @ B  # ignored by both sides' dynamics
    else:
        q_il = quat_normalize(np.array([0.7, -0.2, 0.5, 0.1]))
        w_l = np.array([0.001, -0.002, 0.004]) if leader_attitude == "rigid" else np.zeros(3)
    return r_l, v_l, r_f, v_f, q_il, w_l, q_if, w_f


@pytest.mark.parametrize(("leader_mode", "leader_attitude", "force_frame"), CASES)
def test_lvlh_model_matches_inertial_truth(leader_mode, leader_attitude, force_frame):
    _check_against_truth(leader_mode, leader_attitude, force_frame)


@pytest.mark.parametrize(("leader_mode", "leader_attitude", "force_frame"),
                         [CASES[0], CASES[3]])
def test_lvlh_model_matches_inertial_truth_with_j3(leader_mode, leader_attitude, force_frame):
    """J3 on both spacecraft (free leader) or on the follower (controlled one), in the truth
    and in the model, to the same tolerances; and J3 matters at that scale: switching it off in
    the truth moves the compared quantity by far more than the tolerance (measured: errors
    9.1e-10 m / 2.3e-11 rad controlled, 1.5e-9 m / 1.6e-11 rad free; J3's effect on p 25 m
    controlled, on the free leader's orbit 29 m and on p 1.2 mm)."""
    _, ref = _check_against_truth(leader_mode, leader_attitude, force_frame, j3=True)
    _, ref_off = _check_against_truth(leader_mode, leader_attitude, force_frame, j3=True,
                                      truth_j3=False, compare=False)
    if leader_mode == "controlled":  # the follower feels the full J3
        assert np.abs(ref["p"] - ref_off["p"]).max() > 1e3 * 1e-3
    else:  # both feel it: the leader's orbit moves, the relative motion barely
        assert np.abs(ref["r_l"] - ref_off["r_l"]).max() > 1e3 * 1e-3
        assert np.abs(ref["p"] - ref_off["p"]).max() > 1e-4


def _check_against_truth(leader_mode, leader_attitude, force_frame, j3=False, truth_j3=None,
                         compare=True):
    """The model against the truth over T (``truth_j3``: J3 in the truth, default as in the
    model; ``compare=False`` only runs both)."""
    # Centre-of-pressure offsets of 1 mm: full_params' centimetres spin these CubeSat-inertia
    # bodies up to > 0.1 rad/s within 2000 s, where both integrators' own attitude errors reach
    # ~5e-6 rad (measured by halving rtol), so the comparison would test the integrators.
    params = full_params(leader_mode, leader_attitude, force_frame, j3=j3)
    params = replace(
        params,
        leader=replace(params.leader, cp_offset=(0.0, 1e-3, 0.0)),
        follower=replace(params.follower, cp_offset=(0.0, 0.0, 1e-3)),
    )
    prm = params.pack()
    force = np.array([0.05, -0.02, 0.01])
    torque = np.array([2e-6, -1e-6, 5e-8])
    r_l, v_l, r_f, v_f, q_il, w_l, q_if, w_f = _inertial_setup(leader_mode, leader_attitude)
    if leader_attitude == "lvlh":  # the truth derives the leader's attitude from its orbit
        q_il = truth.dcm_to_quat(truth.lvlh_basis(r_l, v_l))
        w_l = np.zeros(3)
    x0 = relative_from_inertial(r_l, v_l, r_f, v_f, q_if, w_f, prm, q_il=q_il, w_l=w_l)[0]

    lead, fol = params.leader, params.follower
    ref = truth.propagate_truth(
        leader_rv0=np.r_[r_l, v_l],
        follower_rv0=np.r_[r_f, v_f],
        leader_q0=q_il,
        leader_w0=w_l,
        follower_q0=q_if,
        follower_w0=w_f,
        t_eval=T,
        m_l=lead.mass,
        m_f=fol.mass,
        J_l=lead.inertia_matrix,
        J_f=fol.inertia_matrix,
        leader_mode=leader_mode,
        leader_attitude=leader_attitude,
        j2=True,
        drag=True,
        gravity_gradient=True,
        drag_torque=True,
        j3=j3 if truth_j3 is None else truth_j3,
        cd_area_l=lead.drag_coefficient * lead.drag_area,
        cd_area_f=fol.drag_coefficient * fol.drag_area,
        cp_l=lead.cp_offset,
        cp_f=fol.cp_offset,
        force=force,
        force_frame=force_frame,
        torque=torque,
    )
    model = simulate(params, x0, T, force, torque, method="adaptive", rtol=1e-12)
    if not compare:
        return model, ref

    # the relative motion is large enough for the comparison to mean something
    assert np.ptp(ref["p"], axis=0).max() > 50.0
    assert np.abs(model.p - ref["p"]).max() < 1e-3
    assert np.abs(model.v - ref["v"]).max() < 1e-6
    att_err = truth.attitude_angle(model.q, ref["q_r"])
    assert att_err.max() < 1e-6
    assert np.abs(model.w - ref["w_r"]).max() < 1e-8
    np.testing.assert_allclose(model.leader_r, ref["r_l"], atol=1e-3)
    if leader_attitude == "rigid":
        assert truth.attitude_angle(model.states[:, L.Q_L], ref["q_il"]).max() < 1e-6
    return model, ref


# --- drag: the adaptive reference across the density table's band edges -----------------------
def _truth_from_state(params, x0, t, rtol=1e-12):
    """The independent truth from the inertial states the model's state ``x0`` stands for."""
    f = follower_inertial(x0, params.pack())
    pert, lead, fol = params.perturbations, params.leader, params.follower
    return truth.propagate_truth(
        leader_rv0=x0[0:6],
        follower_rv0=np.r_[f["r"][0], f["v"][0]],
        leader_q0=f["q_il"][0],
        leader_w0=f["w_l"][0],
        follower_q0=f["q_if"][0],
        follower_w0=f["w_f"][0],
        t_eval=t,
        m_l=lead.mass,
        m_f=fol.mass,
        J_l=lead.inertia_matrix,
        J_f=fol.inertia_matrix,
        leader_mode=params.leader_mode,
        leader_attitude=params.leader_attitude,
        j2=pert.j2,
        drag=pert.drag,
        gravity_gradient=pert.gravity_gradient,
        drag_torque=pert.drag_torque,
        cd_area_l=lead.drag_coefficient * lead.drag_area,
        cd_area_f=fol.drag_coefficient * fol.drag_area,
        cp_l=lead.cp_offset,
        cp_f=fol.cp_offset,
        rtol=rtol,
    )


# measured max |p - p_truth| [m] over 2000 s (docs/model.md, "Validation"):
#              adaptive rtol 1e-11 / 1e-12   without the restarts 1e-11 / 1e-12   RK4 1 s x 2
# controlled   2.1e-7 / 2.4e-8               5.1e-5 / 1.4e-5                      4.2e-7
# free         1.1e-8 / 4.1e-9               4.1e-7 / 4.1e-6                      3.3e-7
# with the attitude states at 0.01 x those tolerances (ATTITUDE_TOL_FACTOR), AMD EPYC:
# controlled   1.2e-8 / 6.9e-9               - / 2.1e-6                           4.2e-7
# free         9.2e-9 / 1.2e-9               - / 4.2e-6                           3.3e-7
# (the blind runs depend on where the steps fall, i.e. on the CPU's rounding)
@pytest.mark.parametrize("leader_mode", ["controlled", "free"])
def test_adaptive_reference_beats_rk4_against_truth_with_drag(leader_mode):
    """The seed's run (J2, drag, gravity-gradient torque) from perigee, where the orbit climbs
    through 11 band edges of the density table (250 to 1000 km) in 2000 s. With a restart at
    every crossing the adaptive reference is more accurate than the env's RK4 (1 s, 2
    substeps); stepping blindly across the edges it was not, and did not improve with rtol (see
    the table above)."""
    params, x0 = seed_scenario(leader_mode)
    t = np.arange(0.0, 2001.0, 1.0)
    ref = _truth_from_state(params, x0, t, rtol=1e-13)
    assert ref["n_segments"] > 10  # the truth, too, restarts at each crossing

    def error(p):
        return np.abs(p - ref["p"]).max()

    e_rk4 = error(simulate(params, x0, t).p)
    e_11 = error(simulate(params, x0, t, method="adaptive").p)
    u, prm = np.zeros(6), params.pack()
    sol = solve_adaptive(x0, u, prm, (0.0, 2000.0), t_eval=t, rtol=1e-12)
    e_12 = error(sol.y[L.P].T)
    assert e_11 < e_rk4 < 5e-6
    assert e_12 < 0.2 * e_rk4
    # 11 crossings of the follower (250 to 1000 km), and as many of the free leader, whose
    # density then matters
    assert sol.success and sol.n_segments == (23 if leader_mode == "free" else 12)
    blind = solve_adaptive(x0, u, prm, (0.0, 2000.0), t_eval=t, rtol=1e-12, band_edges=False)
    assert error(blind.y[L.P].T) > 20 * e_12  # measured 306x (controlled), 3600x (free)


def test_adaptive_band_restarts_output_and_no_drag_path():
    """Without drag nothing changes (one plain solve_ivp run); with it, t_eval is honoured, the
    step-by-step output (t_eval None) ends at the same state, and so does a run split in two."""
    params, x0 = seed_scenario("free", perturbations=Perturbations(drag=False))
    prm, u = params.pack(), np.zeros(6)
    t = np.linspace(0.0, 300.0, 7)
    a = solve_adaptive(x0, u, prm, (0.0, 300.0), t_eval=t)
    b = solve_adaptive(x0, u, prm, (0.0, 300.0), t_eval=t, band_edges=False)
    assert a.n_segments == 1
    np.testing.assert_array_equal(a.y, b.y)

    params, x0 = seed_scenario("free")
    prm = params.pack()
    c = solve_adaptive(x0, u, prm, (0.0, 300.0), t_eval=t)
    np.testing.assert_array_equal(c.t, t)
    assert c.n_segments > 2  # 250 km at ~89 s and 300 km at ~254 s, for both spacecraft
    d = solve_adaptive(x0, u, prm, (0.0, 300.0))
    assert np.all(np.diff(d.t) > 0) and d.t[-1] == 300.0
    np.testing.assert_allclose(d.y[:, -1], c.y[:, -1], rtol=0, atol=1e-9)
    half = solve_adaptive(x0, u, prm, (0.0, 150.0))
    e = solve_adaptive(half.y[:, -1], u, prm, (150.0, 300.0))
    np.testing.assert_allclose(e.y[L.P, -1], c.y[L.P, -1], rtol=0, atol=1e-8)
    # the leader's density only matters when it is free (or rigid with the drag torque)
    controlled, _ = seed_scenario("controlled")
    assert density_bodies(controlled.pack()) == (False, True)
    assert density_bodies(prm) == (True, True)


# measured over one orbit (7493 s), RK4 and truth alike: rotation angle +0.0190 deg (controlled)
# and +0.0189 deg (free); attitudes 4.291 and 4.288 deg apart; |w_r| 1.7e-4 against < 2e-6 rad/s
@pytest.mark.parametrize("leader_mode", ["controlled", "free"])
def test_gravity_gradient_effect_on_the_seed_run(leader_mode):
    """What docs/physics.md and formation_env.paper say of the gravity-gradient torque in the seed's
    run: toggled alone, it moves the one-orbit relative attitude's rotation angle by only
    0.019 deg, but turns the follower by 4.3 deg; and it acts only through J2, since with
    J_x = J_y it vanishes while the follower's position stays in its body x-y plane."""
    period = SEED_ORBIT.period()
    t = np.append(np.arange(0.0, period, 1.0), period)
    runs, truths = {}, {}
    for gg in (True, False):
        params, x0 = seed_scenario(leader_mode, perturbations=Perturbations(gravity_gradient=gg))
        runs[gg] = simulate(params, x0, t)
        truths[gg] = _truth_from_state(params, x0, np.array([0.0, period]))
    d_angle, between, w_on, w_off = gravity_gradient_effect(runs[True], runs[False])
    assert 0.015 < d_angle < 0.025
    assert 4.0 < between < 4.6
    assert w_on > 1e-4 > 50 * w_off
    q_on, q_off = truths[True]["q_r"][-1], truths[False]["q_r"][-1]
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    d_truth = np.rad2deg(
        truth.attitude_angle(identity, q_on) - truth.attitude_angle(identity, q_off)
    )
    assert abs(d_truth - d_angle) < 1e-3
    assert abs(np.rad2deg(truth.attitude_angle(q_off, q_on)) - between) < 1e-3
    # without J2 (and drag) the torque does nothing at all
    no_j2 = {
        gg: simulate(
            *seed_scenario(
                leader_mode, perturbations=Perturbations(j2=False, drag=False, gravity_gradient=gg)
            ),
            t[:2001],
        )
        for gg in (True, False)
    }
    assert truth.attitude_angle(no_j2[True].q, no_j2[False].q).max() < 1e-12


# measured max attitude angle against the truth over 2000 s, follower spinning at 0.05 rad/s:
# the env's RK4 (1 s, 2 substeps): 6.0e-8 rad (1 substep: 9.6e-7); adaptive rtol 1e-11 with the
# translational tolerances on the attitude states too (the old default): 4.1e-9 rad; with
# ATTITUDE_TOL_FACTOR = 0.01: 3.3e-11 rad
def test_adaptive_attitude_accuracy_on_a_spinning_follower():
    """The adaptive method resolves the attitude of a follower spinning at 0.05 rad/s about
    its body z axis (the seed's run, free rigid leader, J2, drag, gravity gradient) to better
    than 5e-10 rad over 2000 s against the independent truth, and beats the env's RK4 at 1 s by
    far more than 10x (the env's integrator: 1 s, 2 substeps); with the old tolerances
    (attitude states at the translational rtol and atol 1e-12) it was 4.1e-9 rad off
    (measured), failing both, and 7.0e-12 rad/s in the rate, failing the rate bound."""
    params, x0 = seed_scenario("free", leader_attitude="rigid")
    x0 = x0.copy()
    x0[L.W_R] = [0.0, 0.0, 0.05]
    t = np.arange(0.0, 2001.0, 1.0)
    ref = _truth_from_state(params, x0, t[::10], rtol=1e-13)
    adaptive = simulate(params, x0, t[::10], method="adaptive")
    rk4 = simulate(params, x0, t)
    e_adaptive = truth.attitude_angle(adaptive.q, ref["q_r"]).max()
    e_rk4 = truth.attitude_angle(rk4.q[::10], ref["q_r"]).max()
    assert e_adaptive < 5e-10
    assert e_adaptive < 0.01 * e_rk4
    assert np.abs(adaptive.w - ref["w_r"]).max() < 1e-12  # measured 6.2e-14 (old: 7.0e-12)
    # it does spin: 100 rad about z in 2000 s
    assert np.ptp(np.unwrap(2.0 * np.arctan2(ref["q_r"][:, 3], ref["q_r"][:, 0]))) > 50.0
