"""The LVLH model against the independent inertial truth (tests/dynamics/truth.py).

Both spacecraft are set up in ECI; the model's relative state is formed from them by the
package, the truth propagates them in ECI and forms the relative state with its own code. Over
2000 s on the seed's e = 0.2 orbit the two must agree within 1 mm and 1e-6 rad, in both leader
modes, with J2, drag, gravity-gradient and drag torques, a constant thrust and torque, and a
tumbling follower.
"""

from dataclasses import replace

import numpy as np
import pytest

from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_normalize
from formation_env.dynamics.orbit import Elements, elements_to_eci
from formation_env.dynamics.state import relative_from_inertial
from formation_env.simulation import simulate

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
    # Centre-of-pressure offsets of 1 mm: full_params' centimetres spin these CubeSat-inertia
    # bodies up to > 0.1 rad/s within 2000 s, where both integrators' own attitude errors reach
    # ~5e-6 rad (measured by halving rtol), so the comparison would test the integrators.
    params = full_params(leader_mode, leader_attitude, force_frame)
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
        cd_area_l=lead.drag_coefficient * lead.drag_area,
        cd_area_f=fol.drag_coefficient * fol.drag_area,
        cp_l=lead.cp_offset,
        cp_f=fol.cp_offset,
        force=force,
        force_frame=force_frame,
        torque=torque,
    )
    model = simulate(params, x0, T, force, torque, method="adaptive", rtol=1e-12)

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
