"""Frames of a Formation6DOF episode with matplotlib (imported lazily, only when rendering).

Left: the relative trajectory in the leader's LVLH frame (x radial, y along-track, z normal),
the leader and its keep-out sphere at the origin, the target, the follower's body axes
(solid, x red, y green, z blue, labelled x_b y_b z_b) and the desired axes at the target
(dashed and longer, labelled x_d y_d z_d). Right: position and attitude error histories (log
scale) with the success tolerances (dotted, in the legends). Top: time and current errors.

Speed (issue 11: a video of a 2000-step episode): the figure and its artists are built once on
an Agg canvas. Everything that depends only on the axis limits and the configuration (axes,
ticks, labels, legends, keep-out sphere, target, tolerance lines) is drawn into a cached
background; a frame restores it, draws the few moving artists (path, axes triads, markers,
error curves; the 3D ones projected here in one go) and pastes pre-rendered text (axis labels,
a monospace readout of the numbers), since drawing text is the slow part of matplotlib. The
axis limits are quantised ("nice" spans, a centre on a grid, whole decades), so the background
is redrawn only about ten times per episode. A frame is a pure function of the history it is
given: the same history gives the same pixels, whatever was drawn before.
``benchmarks/render_speed.py`` measures it (a few ms per frame).

Memory: the env records into a :class:`RenderHistory` (:mod:`formation_env.render_history`),
bounded to the points a frame draws. The pasted text is :mod:`formation_env.render_text`'s;
the seed's pyplot figures (:func:`seed_figures`, :func:`clean_title`) are
:mod:`formation_env.figures`'s. Their names are re-exported here.
"""

from __future__ import annotations

import math

import numpy as np

from formation_env.config import EnvConfig
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import lvlh_basis, quat_to_dcm
from formation_env.figures import clean_title, seed_figures  # noqa: F401  (re-exported)
from formation_env.render_history import MAX_HISTORY_POINTS, RenderHistory  # noqa: F401
from formation_env.render_text import DPI, Readout, label_sprite, paste

_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")
_NICE = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0)
_MIN_ERROR = 1e-6  # floor of the error curves on the log axes
_CENTRE_STEPS = 5  # the 3D box's centre is on a grid of its span / 5


def leader_body_in_lvlh(x, leader_attitude: str) -> np.ndarray:
    """R^l_lb (3, 3): the leader's body axes as LVLH columns, from a state x (26,)."""
    if leader_attitude == "lvlh":
        return np.eye(3)
    R_il = lvlh_basis(x[L.R_L], x[L.V_L])
    return R_il.T @ quat_to_dcm(x[L.Q_L])


def body_axes_in_lvlh(x, leader_attitude: str) -> np.ndarray:
    """R^l_fb (3, 3): the follower's body axes as LVLH columns, from a state x (26,)."""
    R_r = quat_to_dcm(x[L.Q_R])
    if leader_attitude == "lvlh":
        return R_r
    return leader_body_in_lvlh(x, leader_attitude) @ R_r


def desired_axes_in_lvlh(x, target, leader_attitude: str) -> np.ndarray:
    """The desired follower body axes (target attitude q_d, relative to the leader's body) as
    LVLH columns (3, 3), for the leader's attitude in state x (26,)."""
    Rd = quat_to_dcm(np.asarray(target)[3:7])
    if leader_attitude == "lvlh":
        return Rd
    return leader_body_in_lvlh(x, leader_attitude) @ Rd


def nice_ceil(x: float, series=_NICE) -> float:
    """The smallest value of ``series`` x 10^k (default {1, 1.5, 2, 3, 4, 5, 6, 8}) that is
    >= x > 0."""
    e = math.floor(math.log10(x))
    for m in (*series, 10.0):
        v = m * 10.0**e
        if v >= x * (1 - 1e-12):
            return float(f"{v:.6g}")
    return 10.0 ** (e + 1)


def _decades(values, tol) -> tuple[float, float]:
    """Log-axis limits that hold the finite ``values``, and ``tol`` with a decade either side: the
    upper one a whole decade, the lower one a multiple of 3 decades (few changes)."""
    v = values[np.isfinite(values)]
    lo = min(float(v.min()) if v.size else tol, 0.1 * tol)
    hi = max(float(v.max()) if v.size else tol, 10.0 * tol)
    lo_e = 3 * math.floor(math.floor(math.log10(max(lo, _MIN_ERROR)) + 1e-9) / 3)
    hi_e = max(math.ceil(math.log10(max(hi, _MIN_ERROR)) - 1e-9), lo_e + 3)
    return 10.0**lo_e, 10.0**hi_e


def _rgb_copy(buffer):
    """The RGB channels of an (h, w, 4) uint8 buffer as a fresh (h, w, 3) array (three plane
    copies are much faster than one strided copy)."""
    out = np.empty((*buffer.shape[:2], 3), np.uint8)
    for k in range(3):
        out[..., k] = buffer[..., k]
    return out


def _build_axes(fig):
    """The renderer's three axes on ``fig``: the 3D view, the position and attitude errors."""
    from matplotlib.ticker import LogLocator, MaxNLocator, NullLocator

    ax3 = fig.add_axes((-0.02, 0.10, 0.56, 0.84), projection="3d")
    ax3.set_box_aspect((1, 1, 1), zoom=0.92)
    ax3.view_init(elev=25, azim=-60)
    ax3.set_xlabel("x radial [m]", fontsize=8, labelpad=2)
    ax3.set_ylabel("y along-track [m]", fontsize=8, labelpad=2)
    ax3.set_zlabel("z normal [m]", fontsize=8, labelpad=2)
    ax3.tick_params(labelsize=7, pad=0)
    ax_p = fig.add_axes((0.615, 0.56, 0.37, 0.30))
    ax_a = fig.add_axes((0.615, 0.11, 0.37, 0.30), sharex=ax_p)
    ax_p.tick_params(labelbottom=False, labelsize=7)
    ax_a.tick_params(labelsize=7)
    for a, label in ((ax_p, "position error [m]"), (ax_a, "attitude error [deg]")):
        a.set_yscale("log")
        a.yaxis.set_major_locator(LogLocator(base=10.0, numticks=8))
        a.yaxis.set_minor_locator(NullLocator())  # dozens of minor ticks: slow to draw
        a.set_ylabel(label, fontsize=8)
        a.grid(True, which="major", alpha=0.3)
    ax_a.xaxis.set_major_locator(MaxNLocator(6))
    for a in (ax3, ax_p, ax_a):
        a.patch.set_visible(False)  # white anyway; so that it covers nothing of the base
    for axis in (ax3.xaxis, ax3.yaxis, ax3.zaxis):
        axis.set_major_locator(MaxNLocator(5))
    ax_a.set_xlabel("time [s]", fontsize=8)
    return ax3, ax_p, ax_a


class FormationRenderer:
    """Draws episode histories into fixed-size RGB frames; ``human=True`` also shows each frame
    in a pyplot window.

    Args:
        config: the env's configuration (keep-out radius, tolerances, leader attitude mode).
        human: show the frames in an interactive pyplot window too.
        size: frame size in pixels (width, height).
    """

    def __init__(self, config: EnvConfig, human: bool = False, size=(960, 480)):
        self.config = config
        self.human = human
        self.size = (int(size[0]), int(size[1]))
        self._fig = None
        self._plt = None
        self._window = None
        self._base = self._bg = self._bg_key = None
        self._hist = None

    # --- figure -------------------------------------------------------------------------------
    def _build(self):
        """The figure: axes, static artists, moving artists, legends (in this order)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        w, h = self.size
        fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI, facecolor="white")
        FigureCanvasAgg(fig)
        ax3, ax_p, ax_a = _build_axes(fig)
        tol_p, tol_a = self._build_static(fig, ax3, ax_p, ax_a)
        self._build_moving(fig, ax3, ax_p, ax_a)
        self._build_legends(fig, ax_p, ax_a, tol_p, tol_a)
        self._fig, self._ax3, self._ax_p, self._ax_a = fig, ax3, ax_p, ax_a
        self._base = self._bg = self._bg_key = None

    def _build_static(self, fig, ax3, ax_p, ax_a):
        """The artists drawn into the background; returns the two tolerance lines."""
        task = self.config.task
        u, v = np.mgrid[0 : 2 * np.pi : 13j, 0 : np.pi : 7j]
        r = task.keep_out_radius
        ax3.plot_wireframe(
            r * np.cos(u) * np.sin(v), r * np.sin(u) * np.sin(v), r * np.cos(v),
            color="0.6", lw=0.4,
        )
        ax3.plot([0], [0], [0], "o", ms=5, color="k")
        self._target = ax3.plot([0], [0], [0], "*", ms=11, color="tab:orange", mec="k",
                                mew=0.4)[0]
        tol_p = ax_p.axhline(task.success_position, color="0.35", ls=":", lw=1.0)
        tol_a = ax_a.axhline(task.success_attitude_deg, color="0.35", ls=":", lw=1.0)
        fig.text(0.01, 0.975, "Formation6DOF-v0: follower relative to the leader (LVLH)",
                 ha="left", va="top", fontsize=9)
        fig.text(0.99, 0.935, f"success: position error <= {task.success_position:g} m, "
                 f"attitude error <= {task.success_attitude_deg:g} deg (and rates), held "
                 f"{task.success_hold_time:g} s", ha="right", va="top", fontsize=7, color="0.3")
        return tol_p, tol_a

    def _build_moving(self, fig, ax3, ax_p, ax_a):
        """The moving artists, drawn per frame in this order. The 3D ones are 2D artists on
        points projected here with the 3D axes' projection (one projection for all, no
        re-layout)."""
        from matplotlib.collections import LineCollection
        from matplotlib.lines import Line2D

        anim = dict(animated=True)
        on3 = dict(transform=ax3.transData, **anim)
        self._path = Line2D([], [], color="0.25", lw=1.0, **on3)
        self._triads = LineCollection(
            [], colors=list(_AXIS_COLORS) * 2, linewidths=[1.0] * 3 + [2.0] * 3,
            linestyles=["--"] * 3 + ["-"] * 3, **on3,
        )
        self._start = Line2D([], [], ls="none", marker="o", ms=4, mfc="none", mec="0.25",
                             **on3)
        self._current = Line2D([], [], ls="none", marker="D", ms=5, color="0.15", **on3)
        for a in (self._path, self._triads, self._start, self._current):
            a.set_figure(fig)
        self._err_p = ax_p.plot([], [], color="tab:blue", lw=1.0, **anim)[0]
        self._err_a = ax_a.plot([], [], color="tab:purple", lw=1.0, **anim)[0]
        self._moving = [self._path, self._triads, self._start, self._current, self._err_p,
                        self._err_a]
        # changing numbers: monospace readouts pasted onto the frame (Text is slow to draw)
        self._readout = Readout(8)
        # axis labels at the triads' tips: desired x_d y_d z_d, then body x_b y_b z_b
        self._labels = [
            label_sprite(f"${c}_{s}$", _AXIS_COLORS[k], 8 if s == "b" else 7,
                         "bold" if s == "b" else "normal")
            for s in "db" for k, c in enumerate("xyz")
        ]

    def _build_legends(self, fig, ax_p, ax_a, tol_p, tol_a):
        """The legends (static): outside the data areas, so nothing moving covers them."""
        from matplotlib.lines import Line2D

        task = self.config.task
        r = task.keep_out_radius
        handles = [
            Line2D([], [], color="0.25", lw=1.0, label="follower path"),
            Line2D([], [], marker="o", ls="none", ms=4, mfc="none", mec="0.25", label="start"),
            Line2D([], [], marker="D", ls="none", ms=5, color="0.15", label="follower now"),
            Line2D([], [], marker="o", ls="none", ms=5, color="k", label="leader"),
            Line2D([], [], color="0.6", lw=0.8, label=f"keep-out sphere {r:g} m"),
            Line2D([], [], marker="*", ls="none", ms=10, color="tab:orange", mec="k", mew=0.4,
                   label="target"),
            Line2D([], [], color="0.3", lw=2.0, label="body axes $x_b$ $y_b$ $z_b$"),
            Line2D([], [], color="0.3", lw=1.0, ls="--", label="desired axes $x_d$ $y_d$ $z_d$"),
        ]
        fig.legend(handles=handles, loc="lower left", bbox_to_anchor=(0.005, 0.0), ncol=4,
                   fontsize=7, frameon=False, handlelength=1.8, columnspacing=1.0)
        fig.text(0.01, 0.085, "axes: x red, y green, z blue", fontsize=7, color="0.3")
        for a, err, tol, lab, tval, unit in (
            (ax_p, self._err_p, tol_p, "position error", task.success_position, "m"),
            (ax_a, self._err_a, tol_a, "attitude error", task.success_attitude_deg, "deg"),
        ):
            err.set_label(lab)
            tol.set_label(f"success tolerance {tval:g} {unit}")
            a.legend(handles=[err, tol], loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=2,
                     fontsize=7, frameon=False, borderaxespad=0.2)

    def _figure(self):
        if self._fig is None:
            self._build()
        return self._fig

    # --- history --------------------------------------------------------------------------
    def _arrays(self, history):
        """Positions (n, 3) and errors (n, 2) of ``history``, appended incrementally while the
        same list grows (rebuilt when it is another list or its known part changed)."""
        n = len(history)
        c = self._hist
        if (
            c is None
            or c["ref"] is not history
            or n < c["n"]
            or (c["n"] and history[c["n"] - 1] is not c["last"])
        ):
            c = self._hist = {"ref": history, "n": 0, "last": None,
                              "P": np.empty((max(n, 256), 3)), "E": np.empty((max(n, 256), 2))}
        if n > c["n"]:
            if n > len(c["P"]):
                m = max(n, 2 * len(c["P"]))
                for key in ("P", "E"):
                    grown = np.empty((m, c[key].shape[1]))
                    grown[: c["n"]] = c[key][: c["n"]]
                    c[key] = grown
            new = history[c["n"] : n]
            c["P"][c["n"] : n] = [np.asarray(h[0], dtype=float)[L.P] for h in new]
            c["E"][c["n"] : n] = [(float(h[2]), float(h[3])) for h in new]
            c["n"], c["last"] = n, history[-1]
        return c["P"][:n], c["E"][:n]

    # --- drawing ----------------------------------------------------------------------------
    def _limits(self, P, E, target, t_last, dt):
        """The quantised background key, one part per region: (3D box and target), (time and
        position error axes), (time and attitude error axes)."""
        task = self.config.task
        pts = np.vstack([P, target[None, :3], np.zeros((1, 3))])
        pts = pts[np.isfinite(pts).all(axis=1)]
        span = max(float(np.ptp(pts, axis=0).max()), 4.0 * task.keep_out_radius)
        span = nice_ceil(span)
        step = span / _CENTRE_STEPS
        center = tuple(math.floor(c / step + 0.5) for c in 0.5 * (pts.max(0) + pts.min(0)))
        t_max = nice_ceil(max(t_last, 10.0 * dt, 1e-9), (1.0, 2.0, 5.0))
        return (
            (span, center, tuple(float(v) for v in target[:3])),
            (t_max, _decades(E[:, 0], task.success_position)),
            (t_max, _decades(E[:, 1], task.success_attitude_deg)),
        )

    def _regions(self):
        """The figure's three background regions (left: 3D; right top / bottom: the error
        panels), each a pixel box with the axes drawn in it. Nothing drawn crosses them."""
        from matplotlib.transforms import Bbox

        W, H = self.size
        xs, ys = math.floor(0.556 * W), math.floor(0.5 * H)
        return (
            (Bbox.from_extents(0, 0, xs, H), (self._ax3,)),
            (Bbox.from_extents(xs, ys, W, H), (self._ax_p,)),
            (Bbox.from_extents(xs, 0, W, ys), (self._ax_a,)),
        )

    def _background(self, key):
        """Bring each region's cached background up to ``key``: a region whose part of the
        key changed is restored to the base (what never changes: figure texts and legend) and
        its axes are drawn again. Each region is a function of its part of the key only."""
        if self._bg_key is not None and list(key) == self._bg_key:
            return
        canvas = self._fig.canvas
        axes = (self._ax3, self._ax_p, self._ax_a)
        if self._base is None:
            for ax in axes:
                ax.set_visible(False)
            canvas.draw()
            for ax in axes:
                ax.set_visible(True)
            self._base = [canvas.copy_from_bbox(bbox) for bbox, _ in self._regions()]
            self._bg, self._bg_key = [None] * 3, [None] * 3
        (span, center, tgt), (t_max, ylim_p), (_, ylim_a) = key
        step = span / _CENTRE_STEPS
        half = 0.5 * span + 0.5 * step  # holds every point: the centre is off by <= step / 2
        for setter, c in zip((self._ax3.set_xlim, self._ax3.set_ylim, self._ax3.set_zlim),
                             center):
            setter(c * step - half, c * step + half)
        self._ax_p.set_xlim(0.0, t_max)
        self._ax_p.set_ylim(*ylim_p)
        self._ax_a.set_ylim(*ylim_a)
        self._target.set_data_3d([tgt[0]], [tgt[1]], [tgt[2]])
        for i, (bbox, region_axes) in enumerate(self._regions()):
            if key[i] == self._bg_key[i]:
                continue
            canvas.restore_region(self._base[i])
            for ax in region_axes:
                self._fig.draw_artist(ax)
            self._bg[i] = canvas.copy_from_bbox(bbox)
            self._bg_key[i] = key[i]
        self._M = np.array(self._ax3.M)  # the 3D projection of the last draw of ax3

    def _project(self, pts):
        """(n, 3) LVLH points -> their (n, 2) projected data coordinates in the 3D axes."""
        from mpl_toolkits.mplot3d import proj3d

        xs, ys, _ = proj3d.proj_transform(pts[:, 0], pts[:, 1], pts[:, 2], self._M)
        return np.column_stack([xs, ys])

    def draw(self, history, dt: float) -> np.ndarray:
        """Render ``history`` -- a list of (state (26,), target (7,), position error [m],
        attitude error [deg]), or a :class:`RenderHistory` of them -- and return the frame,
        (height, width, 3) uint8."""
        fig = self._figure()
        steps, P, E, x, tgt = self._latest(history)
        n = len(P)
        t_last = ((n - 1) if steps is None else int(steps[-1])) * dt if n else 0.0
        key = self._limits(P, E, tgt, t_last, dt)
        self._background(key)
        canvas = fig.canvas
        for region in self._bg:
            canvas.restore_region(region)
        tips = self._draw_moving(steps, P, E, x, tgt, dt, 0.12 * key[0][0]) if n else None
        frame = _rgb_copy(np.asarray(canvas.buffer_rgba()))
        self._paste_text(frame, tips, t_last, E)
        if self.human:
            self._show(frame)
        return frame

    def _latest(self, history):
        """(step numbers or None (every step), positions (n, 3), errors (n, 2), the newest
        state (26,), its target (7,)) of ``history``; before reset (n = 0) no state and the
        configured target."""
        if isinstance(history, RenderHistory):
            steps, P, E = history.arrays() if len(history) else (None, np.empty((0, 3)),
                                                                  np.empty((0, 2)))
            last = history.last
        else:
            P, E = self._arrays(history)
            steps, last = None, history[-1] if len(history) else None
        if len(P):
            return steps, P, E, np.asarray(last[0], dtype=float), np.asarray(last[1], dtype=float)
        task = self.config.task
        tgt = np.concatenate([task.target_position, task.target_quaternion]).astype(float)
        return steps, P, E, None, tgt

    def _draw_moving(self, steps, P, E, x, tgt, dt, arm):
        """Set and draw the moving artists onto the restored background (triads of ``arm``
        metres); returns the (6, 2) data points of the triads' labels (desired, then body)."""
        mode = self.config.scenario.leader_attitude
        ends = []
        # the desired triad is longer, so that both stay visible when they coincide
        for origin, M, length in ((tgt[:3], desired_axes_in_lvlh(x, tgt, mode), 1.4 * arm),
                                  (P[-1], body_axes_in_lvlh(x, mode), arm)):
            ends += [origin, *(origin + length * M.T), *(origin + (length + 0.25 * arm) * M.T)]
        ends = self._project(np.array(ends))  # per triad: origin, 3 tips, 3 label points
        d, b = ends[:7], ends[7:]
        self._triads.set_segments([[d[0], d[1 + k]] for k in range(3)]
                                  + [[b[0], b[1 + k]] for k in range(3)])
        path = self._project(P)
        self._path.set_data(path[:, 0], path[:, 1])
        self._start.set_data(path[:1, 0], path[:1, 1])
        self._current.set_data(path[-1:, 0], path[-1:, 1])
        t = (np.arange(len(P)) if steps is None else steps) * dt
        self._err_p.set_data(t, np.maximum(E[:, 0], _MIN_ERROR))
        self._err_a.set_data(t, np.maximum(E[:, 1], _MIN_ERROR))
        for artist in self._moving:
            self._fig.draw_artist(artist)
        return np.vstack([d[4:7], b[4:7]])

    def _paste_text(self, frame, tips, t_last, E):
        """Paste the triads' labels at ``tips`` (None: no state yet) and the readout."""
        W, H = self.size
        if tips is None:
            self._readout.paste(frame, "no state yet: call reset()", 0.99 * W,
                                0.975 * H - 12, ha="right")
            return
        disp = self._ax3.transData.transform(tips)
        for sprite, (px, py) in zip(self._labels, disp):
            paste(frame, sprite, px, py)
        self._readout.paste(
            frame,
            f"t = {t_last:.0f} s  position error {E[-1, 0]:.3g} m  "
            f"attitude error {E[-1, 1]:.3g} deg",
            0.99 * W, 0.975 * H - 12, ha="right",
        )

    def _show(self, frame):
        """Show ``frame`` in a pyplot window (created on first use or when it was closed)."""
        import matplotlib
        import matplotlib.pyplot as plt

        self._plt = plt
        gui = matplotlib.get_backend().lower() not in (
            "agg", "pdf", "ps", "svg", "cairo", "template"
        )
        if self._window is None or not plt.fignum_exists(self._window[0].number):
            if gui:
                plt.ion()
            w, h = self.size
            win = plt.figure(figsize=(w / DPI, h / DPI), dpi=DPI)
            ax = win.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            self._window = (win, ax.imshow(frame, interpolation="nearest"))
        else:
            self._window[1].set_data(frame)
        if gui:
            plt.figure(self._window[0].number)  # the active figure: the one plt.pause draws
            plt.pause(1e-3)

    def close(self):
        if self._window is not None and self._plt is not None:
            self._plt.close(self._window[0])
        self._window = None
        self._fig = None
        self._base = self._bg = self._bg_key = None
        self._hist = None
