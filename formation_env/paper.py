"""Reproduce the seed paper's section-4 simulation: ``python -m formation_env.paper``.

The leader is at perigee of the seed orbit (perigee radius 6621 km, e = 0.2, i = 10 deg),
held on LVLH; the follower starts 10 m behind along-track with the leader's inertial velocity
and attitude, and no control acts (U = 0). Both spacecraft are 100 kg with
J = diag(0.06, 0.06, 0.003) kg m^2; for drag (the seed gives no data) both have 1 m^2 and
C_d = 2.2. J2, drag and the gravity-gradient torque act. It runs both leader modes:

* ``controlled`` -- the seed's "leader perfectly controlled": the follower feels its FULL J2 and
  drag (ERRATA 22), which is what makes the seed's figures drift;
* ``free`` -- both spacecraft perturbed: only the differential perturbation acts.

Each mode is also run without perturbations, so the printout separates what the perturbations
add from the natural (periodic, ERRATA 21) relative motion. Figures like the seed's Figures 3
(relative position and velocity) and 4 (relative attitude and angular velocity) are written as
PNG to ``--out`` (default ``docs/figures``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from formation_env.dynamics.frames import quat_angle
from formation_env.dynamics.params import Perturbations
from formation_env.simulation import SEED_ORBIT, seed_scenario, simulate

NO_PERTURBATIONS = Perturbations(j2=False, drag=False, gravity_gradient=False, drag_torque=False)


def run(leader_mode, t, perturbed=True):
    """The seed's scenario in one leader mode over times ``t`` [s]; returns a Trajectory."""
    params, x0 = seed_scenario(
        leader_mode, perturbations=Perturbations() if perturbed else NO_PERTURBATIONS
    )
    return simulate(params, x0, t, method="rk4", substeps=2)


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
        if not args.no_figures:
            for path in _figures(traj, mode, args.out):
                print(f"  wrote {path}")


if __name__ == "__main__":
    main()
