"""The seed paper's Figures 3 and 4 of one trajectory (:func:`seed_figures`: translation and
rotation, each component over time, with the target as dashed lines), with pyplot, written to
PNG files; :func:`clean_title` keeps file-system paths out of their titles. Used by
``formation_env.paper`` and ``agents.plots``; apart from the frame renderer
(:mod:`formation_env.render`), which draws with no pyplot at all.
"""

from __future__ import annotations

import re

_TOKEN = re.compile(r"(?:[A-Za-z]:)?[^\s,;:()\[\]'\"]+")
_ROOTED = re.compile(r"^(?:[A-Za-z]:[\\/]|~?[\\/]|\.{1,2}[\\/])")
_FILE_EXT = re.compile(
    r"^(.+)\.(?:zip|pkl|pickle|pt|pth|npz|npy|yml|yaml|json|csv|png|pdf|txt|log|gz)$"
)


def _clean_token(m):
    tok = m.group(0)
    if _ROOTED.match(tok) or tok.count("/") + tok.count("\\") >= 2:
        parts = [p for p in re.split(r"[\\/]", tok) if p]
        tok = parts[-1] if parts else ""
    ext = _FILE_EXT.match(tok)
    return ext.group(1) if ext else tok


def clean_title(text: str) -> str:
    """A figure title without file-system paths or file names: a path (rooted, or with two
    or more separators) keeps only its last component and a file name loses its extension
    (``/tmp/x/run3/model.zip`` -> ``model``); units such as ``m/s`` are left alone."""
    text = _TOKEN.sub(_clean_token, str(text))
    return re.sub(r"\s+", " ", text).strip()


def seed_figures(t, p, v, q, w, title, paths, target_p=None, target_q=None):
    """Write the seed's Figures 3 and 4 for one trajectory as PNG files.

    Args:
        t: (m,) times [s]; p, v: (m, 3) relative position [m] and velocity [m/s] (LVLH);
            q: (m, 4) relative quaternion; w: (m, 3) relative angular velocity [rad/s].
        title: appended to both figure titles (paths and file names in it are reduced by
            :func:`clean_title`).
        paths: the two output files (Figure 3: translation, Figure 4: rotation).
        target_p, target_q: drawn as dashed lines of the component's colour when given, each in
            the legend ("x target", ...).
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
            (w, [f"w_{c}" for c in "xyz"], None, "rel. angular velocity [rad/s]"),
            "Relative attitude and angular velocity (cf. seed Fig. 4)",
        ),
    )
    title = clean_title(title)
    for (top, bottom, heading), path in zip(panels, paths):
        fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        for a, (data, names, target, label) in zip(ax, (top, bottom)):
            for k, name in enumerate(names):
                line = a.plot(t, data[:, k], label=name)[0]
                if target is not None:
                    a.axhline(target[k], color=line.get_color(), ls="--", lw=0.8,
                              label=f"{name} target")
            a.set_ylabel(label)
            a.grid(True, alpha=0.3)
            a.legend(loc="best", ncol=2 if target is not None else 1, fontsize=8)
        ax[1].set_xlabel("time [s]")
        fig.suptitle(f"{heading}: {title}" if title else heading)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
    return list(paths)
