"""What the 3-D replays of :mod:`agents.replay` (Formation envs) and :mod:`agents.replay_dock`
(FormationDock6DOF) share: the recordings' application id, the colours, the boxes of the
spacecraft, Rerun's quaternions and the plots' options."""

from __future__ import annotations

import numpy as np

#: the recordings' application id (a blueprint saved for it applies to every recording)
APPLICATION_ID = "formation-evaluate"

LEADER_COLOR = (120, 140, 160)
FOLLOWER_COLOR = (230, 120, 40)
TARGET_COLOR = (60, 170, 90, 90)
KEEP_OUT_COLOR = (220, 40, 40, 50)
FORCE_COLOR = (230, 60, 200)
TORQUE_COLOR = (60, 120, 230)


def xyzw(R: np.ndarray) -> np.ndarray:
    """Rerun's quaternions (x, y, z, w) of rotation matrices (T, 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()


def box_half_sizes(inertia, size: float) -> np.ndarray:
    """Half edges (3,) [m] of a uniform box with the principal moments ``inertia`` (3,) (edge
    a_x^2 proportional to J_y + J_z - J_x), scaled so that the largest edge is ``size`` m;
    no edge under a tenth of it."""
    J = np.asarray(inertia, dtype=float)
    edges = np.sqrt(np.maximum(J.sum() - 2.0 * J, 0.0))
    edges = edges / edges.max() if edges.max() > 0 else np.ones(3)
    return 0.5 * size * np.maximum(edges, 0.1)


def plot_options(legends: bool) -> dict:
    """The TimeSeriesViews' options: the whole episode on the time axis, the legend or none."""
    import rerun.blueprint as rrb

    whole = rrb.TimeRangeBoundary.infinite()
    return {"axis_x": rrb.TimeAxis(view_range=rrb.TimeRange(start=whole, end=whole)),
            "plot_legend": rrb.PlotLegend(visible=legends)}
