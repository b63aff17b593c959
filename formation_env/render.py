"""Frames of a Formation6DOF episode with matplotlib (imported lazily, only when rendering).

Left: the relative trajectory in the leader's LVLH frame (x radial, y along-track, z normal),
the leader and its keep-out sphere at the origin, the target, and the follower's body axes
(x red, y green, z blue) beside the desired ones (dashed). Right: position and attitude error
histories (log scale).
"""

from __future__ import annotations

import numpy as np

from formation_env.config import EnvConfig
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import lvlh_basis, quat_to_dcm

_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")


def body_axes_in_lvlh(x, leader_attitude: str) -> np.ndarray:
    """R^l_fb (3, 3): the follower's body axes as LVLH columns, from a state x (26,)."""
    R_r = quat_to_dcm(x[L.Q_R])
    if leader_attitude == "lvlh":
        return R_r
    R_il = lvlh_basis(x[L.R_L], x[L.V_L])
    return R_il.T @ quat_to_dcm(x[L.Q_L]) @ R_r


class FormationRenderer:
    """Draws episode histories; ``human=True`` shows them in a pyplot window.

    Args:
        config: the env's configuration (keep-out radius, leader attitude mode).
        human: draw into an interactive pyplot window instead of an off-screen canvas.
        size: figure size in pixels (width, height).
    """

    def __init__(self, config: EnvConfig, human: bool = False, size=(960, 480)):
        self.config = config
        self.human = human
        self.size = size
        self._fig = None
        self._plt = None

    def _figure(self):
        if self._fig is not None:
            return self._fig
        dpi = 100
        figsize = (self.size[0] / dpi, self.size[1] / dpi)
        if self.human:
            import matplotlib.pyplot as plt

            self._plt = plt
            plt.ion()
            self._fig = plt.figure(figsize=figsize, dpi=dpi)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._fig = Figure(figsize=figsize, dpi=dpi)
            FigureCanvasAgg(self._fig)
        return self._fig

    def draw(self, history, dt: float) -> np.ndarray:
        """Render ``history`` -- a list of (state (26,), target (7,), position error [m],
        attitude error [deg]) -- and return the frame, (height, width, 3) uint8."""
        fig = self._figure()
        fig.clear()
        gs = fig.add_gridspec(
            2,
            2,
            width_ratios=(1.25, 1.0),
            left=0.02,
            right=0.98,
            bottom=0.11,
            top=0.92,
            wspace=0.28,
            hspace=0.12,
        )
        ax3 = fig.add_subplot(gs[:, 0], projection="3d")
        ax_p = fig.add_subplot(gs[0, 1])
        ax_a = fig.add_subplot(gs[1, 1], sharex=ax_p)
        task = self.config.task
        mode = self.config.scenario.leader_attitude
        if history:
            X = np.array([h[0] for h in history])
            tgt = history[-1][1]
            P = X[:, L.P]
            ax3.plot(P[:, 0], P[:, 1], P[:, 2], color="0.3", lw=1.0, label="follower")
            pts = np.vstack([P, tgt[None, :3], np.zeros((1, 3))])
            span = max(float(np.ptp(pts, axis=0).max()), 4.0 * task.keep_out_radius)
            center = 0.5 * (pts.max(0) + pts.min(0))
            arm = 0.12 * span
            R = body_axes_in_lvlh(X[-1], mode)
            Rd = quat_to_dcm(tgt[3:])
            for k in range(3):
                ax3.quiver(*P[-1], *(arm * R[:, k]), color=_AXIS_COLORS[k], lw=1.5)
                ax3.quiver(
                    *tgt[:3], *(arm * Rd[:, k]), color=_AXIS_COLORS[k], lw=0.8, linestyle="--"
                )
            ax3.scatter(*tgt[:3], marker="*", s=80, color="tab:orange", label="target")
            for a, c in zip((ax3.set_xlim, ax3.set_ylim, ax3.set_zlim), center):
                a(c - 0.55 * span, c + 0.55 * span)
            t = np.arange(len(history)) * dt
            e_p = np.maximum([h[2] for h in history], 1e-6)
            e_a = np.maximum([h[3] for h in history], 1e-6)
            ax_p.semilogy(t, e_p, color="tab:blue")
            ax_a.semilogy(t, e_a, color="tab:purple")
            fig.suptitle(
                f"t = {t[-1]:.0f} s    position error {history[-1][2]:.3g} m    "
                f"attitude error {history[-1][3]:.3g} deg",
                fontsize=9,
            )
            ax_p.tick_params(labelbottom=False)
        ax3.scatter(0, 0, 0, marker="o", s=30, color="k", label="leader")
        u, v = np.mgrid[0 : 2 * np.pi : 12j, 0 : np.pi : 7j]
        r = task.keep_out_radius
        ax3.plot_wireframe(
            r * np.cos(u) * np.sin(v), r * np.sin(u) * np.sin(v), r * np.cos(v), color="0.7", lw=0.4
        )
        ax3.set_xlabel("x radial [m]")
        ax3.set_ylabel("y along-track [m]")
        ax3.set_zlabel("z normal [m]")
        ax3.legend(loc="upper left", fontsize=7)
        ax_p.axhline(task.success_position, color="0.6", ls=":", lw=0.8)
        ax_a.axhline(task.success_attitude_deg, color="0.6", ls=":", lw=0.8)
        ax_p.set_ylabel("position error [m]")
        ax_a.set_ylabel("attitude error [deg]")
        ax_a.set_xlabel("time [s]")
        fig.canvas.draw()
        frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        if self.human:
            import matplotlib

            if matplotlib.get_backend().lower() not in ("agg", "pdf", "ps", "svg", "cairo"):
                self._plt.pause(1e-3)
        return frame

    def close(self):
        if self._fig is not None and self._plt is not None:
            self._plt.close(self._fig)
        self._fig = None


def seed_figures(t, p, v, q, w, title, paths, target_p=None, target_q=None):
    """Write the seed's Figures 3 and 4 for one trajectory as PNG files.

    Args:
        t: (m,) times [s]; p, v: (m, 3) relative position [m] and velocity [m/s] (LVLH);
            q: (m, 4) relative quaternion; w: (m, 3) relative angular velocity [rad/s].
        title: appended to both figure titles.
        paths: the two output files (Figure 3: translation, Figure 4: rotation).
        target_p, target_q: drawn as dashed lines when given.
    Returns:
        ``paths``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        (
            (p, "xyz", target_p, "relative position [m]"),
            (v, [f"d{c}/dt" for c in "xyz"], None, "relative velocity [m/s]"),
            "Relative position and velocity (cf. seed Fig. 3)",
        ),
        (
            (q, ["eta", "eps1", "eps2", "eps3"], target_q, "relative quaternion [-]"),
            (w, [f"w_{c}" for c in "xyz"], None, "relative angular velocity [rad/s]"),
            "Relative attitude and angular velocity (cf. seed Fig. 4)",
        ),
    )
    for (top, bottom, heading), path in zip(panels, paths):
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for a, (data, names, target, label) in zip(ax, (top, bottom)):
            for k, name in enumerate(names):
                line = a.plot(t, data[:, k], label=name)[0]
                if target is not None:
                    a.axhline(target[k], color=line.get_color(), ls="--", lw=0.8)
            a.set_ylabel(label)
            a.grid(True, alpha=0.3)
            a.legend(loc="best")
        ax[1].set_xlabel("time [s]")
        fig.suptitle(f"{heading}: {title}")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return list(paths)
