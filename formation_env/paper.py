"""Reproduce the seed paper's section-4 simulation: ``python -m formation_env.paper``.

The leader is at perigee of the seed orbit (perigee radius 6621 km, e = 0.2, i = 10 deg),
held on LVLH; the follower starts 10 m behind along-track with the leader's inertial velocity
and attitude, and no control acts (U = 0). Both spacecraft are 100 kg with
J = diag(0.06, 0.06, 0.003) kg m^2; for drag (the seed gives no data) both have 1 m^2 and
C_d = 2.2. J2, drag and the gravity-gradient torque act. It runs both leader modes:

* ``controlled`` -- the seed's "leader perfectly controlled": the follower feels its FULL J2 and
  drag (docs/model.md, correction 22), which is what makes the seed's figures drift;
* ``free`` -- both spacecraft perturbed: only the differential perturbation acts.

Each mode is also run without perturbations, so the printout separates what the perturbations
add from the natural (periodic, docs/model.md correction 21) relative motion, and without the
gravity-gradient torque alone, to show what that torque does to the relative attitude (it acts
only once J2 has moved the follower out of its body x-y plane: J_x = J_y makes it vanish in the
plane). Figures like the seed's Figures 3
(relative position and velocity) and 4 (relative attitude and angular velocity) are written as
PNG to ``--out`` (default ``docs/figures``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from formation_env.dynamics.frames import quat_angle, quat_conj, quat_mul
from formation_env.dynamics.params import Perturbations
from formation_env.simulation import SEED_ORBIT, seed_scenario, simulate

NO_PERTURBATIONS = Perturbations(j2=False, drag=False, gravity_gradient=False, drag_torque=False)


def run(leader_mode, t, perturbed=True, perturbations=None):
    """The seed's scenario in one leader mode over times ``t`` [s]; returns a Trajectory.

    ``perturbed`` False switches every perturbation off; ``perturbations`` (a
    :class:`~formation_env.dynamics.params.Perturbations`) overrides both.
    """
    if perturbations is None:
        perturbations = Perturbations() if perturbed else NO_PERTURBATIONS
    params, x0 = seed_scenario(leader_mode, perturbations=perturbations)
    return simulate(params, x0, t, method="rk4", substeps=2)


def gravity_gradient_effect(traj, without):
    """What the gravity-gradient torque does at the end of ``traj``, against the same run
    ``without`` it: the change of the relative attitude's rotation angle [deg], the angle between
    the two relative attitudes [deg], and |w_r| with and without it [rad/s]."""
    d_angle = np.rad2deg(quat_angle(traj.q[-1]) - quat_angle(without.q[-1]))
    between = np.rad2deg(quat_angle(quat_mul(quat_conj(without.q[-1]), traj.q[-1])))
    return d_angle, between, np.linalg.norm(traj.w[-1]), np.linalg.norm(without.w[-1])


def _figures(traj, leader_mode, out):
    from formation_env.render import seed_figures

    paths = [out / f"paper_{leader_mode}_fig3.png", out / f"paper_{leader_mode}_fig4.png"]
    return seed_figures(
        traj.t, traj.p, traj.v, traj.q, traj.w, f"leader mode '{leader_mode}'", paths
    )


def _row(traj, k):
    p, v, w = traj.p[k], traj.v[k], traj.w[k]
    ang = np.rad2deg(quat_angle(traj.q[k]))
    return (
        f"p = [{p[0]:11.3f} {p[1]:11.3f} {p[2]:11.3f}] m   "
        f"v = [{v[0]:9.5f} {v[1]:9.5f} {v[2]:9.5f}] m/s   "
        f"att = {ang:7.3f} deg   |w| = {np.linalg.norm(w):.2e} rad/s"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"), help="figure folder")
    parser.add_argument("--no-figures", action="store_true", help="print only")
    args = parser.parse_args(argv)
    period = SEED_ORBIT.period()
    t = np.append(np.arange(0.0, period, 1.0), period)
    k1000 = int(np.searchsorted(t, 1000.0))
    if not args.no_figures:
        args.out.mkdir(parents=True, exist_ok=True)
    print(
        f"Seed section 4: leader at perigee, a = {SEED_ORBIT.a / 1e3:.2f} km, e = {SEED_ORBIT.e}, "
        f"i = 10 deg, period {period:.1f} s; follower 10 m behind, U = 0"
    )
    for mode in ("controlled", "free"):
        traj = run(mode, t)
        natural = run(mode, t, perturbed=False)
        print(f"\nleader mode '{mode}'")
        for label, k in (("t = 1000 s", k1000), (f"t = {period:.0f} s (one orbit)", -1)):
            print(f"  {label:26s} perturbed:   {_row(traj, k)}")
            print(f"  {'':26s} unperturbed: {_row(natural, k)}")
        no_gg = run(mode, t, perturbations=Perturbations(gravity_gradient=False))
        d_angle, between, w_on, w_off = gravity_gradient_effect(traj, no_gg)
        print(
            f"  gravity-gradient torque, one orbit (same run without it): rotation angle "
            f"{d_angle:+.4f} deg, attitude {between:.3f} deg apart, |w| {w_on:.2e} against "
            f"{w_off:.2e} rad/s"
        )
        if not args.no_figures:
            for path in _figures(traj, mode, args.out):
                print(f"  wrote {path}")


if __name__ == "__main__":
    main()
