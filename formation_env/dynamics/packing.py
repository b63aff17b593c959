"""How a packed float64 vector is described: :class:`Layout`, a list of named :class:`Block`\\ s,
and the codes that choices (``leader_mode``, ...) are packed as.

The state layout (:mod:`formation_env.dynamics.layout`), the parameter vector
(:mod:`formation_env.dynamics.params`, where each block also says how it is packed) and the
core's observation and per-step records are all built with these. This module imports nothing
of the package, so any of those can use it without an import cycle.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np


class Block(NamedTuple):
    """One block of a packed vector."""

    name: str
    start: int
    size: int
    symbol: str
    meaning: str
    label: str = ""  # a short name for error messages
    pack: Callable[[Any], Any] | None = None  # source object -> the block's value(s)

    @property
    def index(self):
        """An int for a scalar, a slice for a block of several."""
        return self.start if self.size == 1 else slice(self.start, self.start + self.size)


class Layout:
    """Builds the named indices of a packed float64 vector from one description."""

    def __init__(self, title):
        self.title = title
        self.blocks: list[Block] = []
        self.size = 0

    def add(self, name, size, symbol, meaning, label="", pack=None):
        """Append a block of ``size`` floats; returns its index (int, or slice when size > 1).

        ``pack``, where given, maps the object the vector is packed from to the block's value
        (a number, or ``size`` numbers): :meth:`pack` then fills the whole vector."""
        block = Block(name, self.size, size, symbol, meaning, label, pack)
        self.blocks.append(block)
        self.size += size
        return block.index

    def indices(self):
        """``{block name: index}`` (an int, or a slice when the block has several floats)."""
        return {b.name: b.index for b in self.blocks}

    def pack(self, source):
        """The ``(size,)`` float64 vector of ``source``: each block's ``pack(source)``, in order."""
        out = np.zeros(self.size)
        for b in self.blocks:
            if b.pack is None:
                raise TypeError(f"{self.title} block {b.name} declares no packing")
            out[b.index] = b.pack(source)
        return out

    def table(self):
        """The layout as an rst table (slice, symbol, meaning)."""
        rows = [(f"{b.start}" if b.size == 1 else f"{b.start}:{b.start + b.size}", b.symbol,
                 b.meaning) for b in self.blocks]
        head = ("slice", "symbol", "meaning")
        w = [max(len(r[k]) for r in [*rows, head]) for k in range(3)]
        rule = " ".join("=" * n for n in w)

        def line(r):
            return " ".join(c.ljust(n) for c, n in zip(r, w, strict=True)).rstrip()

        return "\n".join([self.title, "", rule, line(head), rule,
                          *map(line, rows), rule])


# --- choices: name -> packed code (the kernel tests the named codes below) --------------------
#: ``leader_mode`` values (in the order errors and docs list them) and their codes.
LEADER_MODE_CODES = {"free": 1, "controlled": 0}
#: ``leader_attitude`` values and codes.
LEADER_ATTITUDE_CODES = {"lvlh": 0, "inertial": 1, "rigid": 2}
#: ``force_frame`` values and codes (the position in FORCE_FRAMES equals the code).
FORCE_FRAME_CODES = {"lvlh": 0, "body": 1}
LEADER_MODES = tuple(LEADER_MODE_CODES)
LEADER_ATTITUDES = tuple(LEADER_ATTITUDE_CODES)
FORCE_FRAMES = tuple(FORCE_FRAME_CODES)
FREE, CONTROLLED = LEADER_MODE_CODES["free"], LEADER_MODE_CODES["controlled"]
ATT_LVLH, ATT_INERTIAL, ATT_RIGID = (LEADER_ATTITUDE_CODES[k] for k in LEADER_ATTITUDES)
FRAME_LVLH, FRAME_BODY = FORCE_FRAME_CODES["lvlh"], FORCE_FRAME_CODES["body"]
assert all(FORCE_FRAMES.index(k) == v for k, v in FORCE_FRAME_CODES.items())
