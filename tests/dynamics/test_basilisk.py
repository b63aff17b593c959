"""An external cross-check: the LVLH model against Basilisk (``pip install bsk``).

Two Basilisk ``spacecraft.Spacecraft`` hubs fly in Earth orbit, each under Basilisk's own
gravity effector: point mass plus a degree-2 spherical-harmonics field whose only coefficient is
the normalised ``C20 = -J2 / sqrt(5)`` (i.e. J2 alone), integrated with Basilisk's RKF78 at
tolerance 1e-12. Basilisk is given this project's constants (:mod:`formation_env.constants`):
``mu = MU_EARTH = 3.986004418e14 m^3/s^2``, ``R_E = R_EARTH = 6378137 m`` and
``J2 = J2_EARTH = 1.08262668e-3``. Their ECI states over 2000 s are turned into the follower's
position and velocity in the leader's LVLH frame by the independent truth's code
(:func:`tests.dynamics.truth.relative_from_inertial`) and compared with
:func:`formation_env.simulation.simulate` (adaptive, rtol 1e-12) from the same initial states,
J2 on, drag and torques off, free leader. The follower is a torque-free rigid body spinning at
~0.055 rad/s; the project's leader is held inertial with the identity attitude, so its relative
attitude is the follower's inertial attitude, compared with Basilisk's hub attitude (MRPs).

The comparison is made with J2 and without: the J2 effect (the difference between the two
relative trajectories, 0.80 m in position) is printed beside the model-Basilisk difference.
Measured (AMD EPYC, bsk 2.12.1): |dp| <= 8.3e-9 m (J2) and 1.3e-8 m (no J2), |dv| <= 1.3e-11
m/s, attitude 2.6e-10 rad, rate 5.5e-13 rad/s; ~5 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("Basilisk")

from Basilisk.simulation import spacecraft, svIntegrators
from Basilisk.simulation.gravityEffector import GravBodyData
from Basilisk.simulation.sphericalHarmonicsGravityModel import (
    SphericalHarmonicsGravityModel,
)
from Basilisk.utilities import RigidBodyKinematics, SimulationBaseClass, macros

from formation_env.constants import J2_EARTH, MU_EARTH, R_EARTH
from formation_env.dynamics.orbit import Elements, elements_to_eci
from formation_env.dynamics.params import ModelParams, Perturbations, Spacecraft
from formation_env.dynamics.state import relative_from_inertial
from formation_env.simulation import simulate

from . import truth

T_END = 2000.0  # [s]
DT = 10.0  # Basilisk task rate = output spacing [s]; RKF78 substeps inside it
MASS = 100.0  # [kg], both
J_LEADER = np.diag([0.06, 0.06, 0.003])  # [kg m^2]
J_FOLLOWER = np.diag([0.06, 0.05, 0.03])  # [kg m^2]


def _earth(j2: bool) -> GravBodyData:
    """Basilisk's Earth with this project's mu and R_E, and J2 as a degree-2 harmonic."""
    earth = GravBodyData()
    earth.planetName = "earth"
    earth.isCentralBody = True
    earth.mu = MU_EARTH
    earth.radEquator = R_EARTH
    if j2:
        harmonics = SphericalHarmonicsGravityModel()
        harmonics.muBody = MU_EARTH
        harmonics.radEquator = R_EARTH
        harmonics.maxDeg = 2
        # fully normalised coefficients: C20_bar = C20 / sqrt(5) = -J2 / sqrt(5)
        harmonics.cBar = [[1.0], [0.0, 0.0], [-J2_EARTH / math.sqrt(5.0), 0.0, 0.0]]
        harmonics.sBar = [[0.0], [0.0, 0.0], [0.0, 0.0, 0.0]]
        earth.gravityModel = harmonics
    return earth


def _basilisk(leader_rv, follower_rv, q_if, w_f, j2):
    """Both spacecraft propagated by Basilisk; per body a dict of t, r, v (ECI), q, w."""
    sim = SimulationBaseClass.SimBaseClass()
    process = sim.CreateNewProcess("dynamics")
    process.addTask(sim.CreateNewTask("task", macros.sec2nano(DT)))
    earth = _earth(j2)
    recorders, keep = [], []  # keep: the integrators must outlive this function's setup
    for name, rv, J, q, w in (("leader", leader_rv, J_LEADER, [1.0, 0, 0, 0], np.zeros(3)),
                              ("follower", follower_rv, J_FOLLOWER, q_if, w_f)):
        sc = spacecraft.Spacecraft()
        sc.ModelTag = name
        sc.hub.mHub = MASS
        sc.hub.IHubPntBc_B = J.tolist()
        sc.hub.r_CN_NInit = list(rv[:3])
        sc.hub.v_CN_NInit = list(rv[3:])
        sc.hub.sigma_BNInit = list(RigidBodyKinematics.EP2MRP(q))
        sc.hub.omega_BN_BInit = list(w)
        sc.gravField.gravBodies = spacecraft.GravBodyVector([earth])
        integrator = svIntegrators.svIntegratorRKF78(sc)
        integrator.relTol = 1e-12
        integrator.absTol = 1e-12
        sc.setIntegrator(integrator)
        keep.append(integrator)
        sim.AddModelToTask("task", sc)
        recorder = sc.scStateOutMsg.recorder()
        sim.AddModelToTask("task", recorder)
        recorders.append(recorder)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(T_END))
    sim.ExecuteSimulation()
    return [{
        "t": np.asarray(rec.times()) / 1e9,  # [ns] -> [s]
        "r": np.array(rec.r_BN_N), "v": np.array(rec.v_BN_N),
        "q": np.array([RigidBodyKinematics.MRP2EP(s) for s in np.array(rec.sigma_BN)]),
        "w": np.array(rec.omega_BN_B),
    } for rec in recorders]


def _initial_states():
    """The leader on the seed's e = 0.2 orbit, the follower ~90 m away drifting a few cm/s."""
    el = Elements.from_perigee(6621e3, 0.2, np.deg2rad(10.0), raan=0.4, argp=1.1, nu=0.3)
    r_l, v_l = elements_to_eci(el)
    B = truth.lvlh_basis(r_l, v_l)
    dr = B @ np.array([30.0, -80.0, 20.0])
    r_f = r_l + dr
    v_f = v_l + np.cross(np.cross(r_l, v_l) / (r_l @ r_l), dr) + B @ np.array([0.02, -0.01, 0.03])
    q_if = np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2])
    w_f = np.array([0.02, -0.01, 0.05])
    return np.r_[r_l, v_l], np.r_[r_f, v_f], q_if, w_f


def _run_both(j2):
    leader_rv, follower_rv, q_if, w_f = _initial_states()
    lead, fol = _basilisk(leader_rv, follower_rv, q_if, w_f, j2)
    t = lead["t"]
    assert t[0] == 0.0 and t[-1] == T_END and np.allclose(np.diff(t), DT)
    rel = truth.relative_from_inertial(np.hstack([lead["r"], lead["v"]]),
                                       np.hstack([fol["r"], fol["v"]]),
                                       leader_mode="free", j2=j2, drag=False)
    params = ModelParams(
        leader=Spacecraft(mass=MASS, inertia=tuple(np.diag(J_LEADER)), name="leader"),
        follower=Spacecraft(mass=MASS, inertia=tuple(np.diag(J_FOLLOWER)), name="follower"),
        perturbations=Perturbations(j2=j2, drag=False, gravity_gradient=False),
        leader_mode="free",
        leader_attitude="inertial",
    )
    x0 = relative_from_inertial(leader_rv[:3], leader_rv[3:], follower_rv[:3], follower_rv[3:],
                                q_if, w_f, params.pack(), q_il=np.array([1.0, 0.0, 0.0, 0.0]),
                                w_l=np.zeros(3))[0]
    model = simulate(params, x0, t, method="adaptive", rtol=1e-12)
    return {"p_bsk": rel["p"], "v_bsk": rel["v"], "q_bsk": fol["q"], "w_bsk": fol["w"],
            "p": model.p, "v": model.v, "q": model.q, "w": model.w}


def test_relative_motion_and_attitude_match_basilisk():
    runs = {j2: _run_both(j2) for j2 in (True, False)}
    j2_effect = np.abs(runs[True]["p"] - runs[False]["p"]).max()
    j2_effect_bsk = np.abs(runs[True]["p_bsk"] - runs[False]["p_bsk"]).max()
    for j2, run in runs.items():
        dp = np.abs(run["p"] - run["p_bsk"]).max()
        dv = np.abs(run["v"] - run["v_bsk"]).max()
        d_att = truth.attitude_angle(run["q"], run["q_bsk"]).max()
        dw = np.abs(run["w"] - run["w_bsk"]).max()
        print(f"J2 {'on ' if j2 else 'off'}: model - Basilisk |dp| {dp:.2e} m, |dv| {dv:.2e} m/s, "
              f"attitude {d_att:.2e} rad, rate {dw:.2e} rad/s; J2 effect on p {j2_effect:.2e} m "
              f"(Basilisk's {j2_effect_bsk:.2e} m)")
        assert dp < 1e-6  # measured 8.3e-9 / 1.3e-8 m
        assert dp < 1e-5 * j2_effect
        assert dv < 1e-9  # measured 1.3e-11 m/s
        assert d_att < 1e-8  # measured 2.6e-10 rad
        assert dw < 1e-10  # measured 5.5e-13 rad/s
    # the J2 effect is real (measured 0.80 m on both sides) and the same on both sides
    assert j2_effect > 0.1
    assert abs(j2_effect - j2_effect_bsk) < 1e-5 * j2_effect
    # the follower does spin: ~110 rad in 2000 s
    assert truth.attitude_angle(runs[True]["q"][0], runs[True]["q"]).max() > 1.0
