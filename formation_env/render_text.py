"""Text on the env's frames (:mod:`formation_env.render`), rendered once and pasted.

Drawing text is the slow part of a matplotlib frame, so the renderer draws none per frame:
:func:`label_sprite` renders a label once (the triads' axis names) and :func:`paste`
composites it onto a frame's pixels; :class:`Readout` renders a monospace font's characters
once into cells and pastes changing numbers from them. :func:`matte` renders text over black
and over white, which gives its exact colour and coverage whatever the canvas' alpha
convention. Kept apart from the renderer: these work on pixel arrays, not on its figure.
"""

from __future__ import annotations

import math

import numpy as np

#: The frames' and the sprites' resolution [dots per inch].
DPI = 100


def matte(draw_text, size_px):
    """Render text drawn by ``draw_text(fig)`` on a transparent (w, h) px figure, over black
    and over white: (premultiplied RGB, transmission), both (h, w, 3) float32. Exact colour
    and coverage whatever the canvas' alpha convention."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    layers = []
    for bg in ("black", "white"):
        f = Figure(figsize=(size_px[0] / DPI, size_px[1] / DPI), dpi=DPI, facecolor=bg)
        FigureCanvasAgg(f)
        draw_text(f)
        f.canvas.draw()
        layers.append(np.asarray(f.canvas.buffer_rgba())[..., :3].astype(np.float32))
    on_black, on_white = layers
    return on_black, (on_white - on_black) / 255.0


def label_sprite(text, color, fontsize, weight="normal"):
    """A text label with a white halo, rendered once for pasting onto frames:
    (premultiplied RGB, transmission, anchor row, anchor column), anchored at its centre."""
    import matplotlib.patheffects as pe

    w, h = 120, 60
    rgb, trans = matte(
        lambda f: f.text(0.5, 0.5, text, color=color, fontsize=fontsize, fontweight=weight,
                         ha="center", va="center",
                         path_effects=[pe.withStroke(linewidth=2.0, foreground="white")]),
        (w, h),
    )
    rows, cols = np.nonzero((trans < 1.0 - 1e-6).any(axis=2))
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    return rgb[r0:r1, c0:c1], trans[r0:r1, c0:c1], h / 2.0 - r0, w / 2.0 - c0


def paste(frame, sprite, x, y):
    """Composite ``sprite`` onto ``frame`` (uint8, rows from the top) with its anchor on the
    display point (x, y) (pixels from the bottom-left), clipped to the frame."""
    rgb, trans, ar, ac = sprite
    if not (np.isfinite(x) and np.isfinite(y)):
        return
    H, W = frame.shape[:2]
    r0 = math.floor(H - y - ar + 0.5)
    c0 = math.floor(x - ac + 0.5)
    h, w = trans.shape[:2]
    fr0, fr1 = max(r0, 0), min(r0 + h, H)
    fc0, fc1 = max(c0, 0), min(c0 + w, W)
    if fr0 >= fr1 or fc0 >= fc1:
        return
    sl = (slice(fr0 - r0, fr1 - r0), slice(fc0 - c0, fc1 - c0))
    region = frame[fr0:fr1, fc0:fc1]
    region[...] = np.clip(rgb[sl] + region * trans[sl] + 0.5, 0, 255).astype(np.uint8)


class Readout:
    """Fast changing text (numbers): a monospace font whose characters are rendered once into
    cells and pasted side by side. Characters outside ``CHARS`` show as spaces."""

    CHARS = "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.,:;=+-()[]/%"

    def __init__(self, fontsize, color="black"):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.font_manager import FontProperties

        prop = FontProperties(family="DejaVu Sans Mono", size=fontsize)
        f = Figure(dpi=DPI)
        FigureCanvasAgg(f)
        measure = f.canvas.get_renderer().get_text_width_height_descent
        adv = (measure("0" * 20, prop, ismath=False)[0]
               - measure("0" * 10, prop, ismath=False)[0]) / 10.0
        self.advance = max(math.floor(adv + 0.5), 1)
        pitch = 2 * self.advance + 4
        n = len(self.CHARS)
        w, h = n * pitch, math.ceil(3.0 * fontsize * DPI / 72.0)
        base = h // 3  # baseline, pixels from the bottom

        def draw(fig):
            for i, c in enumerate(self.CHARS):
                fig.text((i + 0.5) * pitch / w, base / h, c, fontproperties=prop, color=color,
                         ha="center", va="baseline")

        rgb, trans = matte(draw, (w, h))
        self.cells = {
            c: (rgb[:, i * pitch : (i + 1) * pitch], trans[:, i * pitch : (i + 1) * pitch],
                h - base, pitch / 2.0)
            for i, c in enumerate(self.CHARS)
        }

    def paste(self, frame, text, x, y, ha="left"):
        """Draw ``text`` with its baseline at display y and its left / right / centre at x."""
        width = len(text) * self.advance
        left = x - {"left": 0.0, "right": width, "center": width / 2.0}[ha]
        left = round(left)
        for k, c in enumerate(text):
            cell = self.cells.get(c)
            if cell is not None:
                paste(frame, cell, left + (k + 0.5) * self.advance, y)
