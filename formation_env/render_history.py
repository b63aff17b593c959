"""The bounded render history of an episode (:class:`RenderHistory`): what the env records at
every step for its frames, plain numpy; the renderer (:mod:`formation_env.render`, which
re-exports it) only reads it.

Memory: a plain list history holds every step's full state (about 660 bytes a step: 332 MiB
over a 500 k-step episode). :class:`RenderHistory` is the bounded history the env records into:
the follower's position and the two errors of at most ``max_points`` steps (default
:data:`MAX_HISTORY_POINTS`, 10 000: about 0.5 MB) and only the newest step's state and target,
which is all a frame shows. Up to ``max_points`` steps it keeps every step, so that the frames
of such episodes (the default 2000-step one) are the same as a full list's; a longer episode is
decimated evenly (every ``stride``-th step, the stride doubling whenever the buffer is full, and
the newest step), so the path and the error curves of a frame are drawn from between
``max_points / 2`` and ``max_points + 1`` points spread over the whole episode.
"""

from __future__ import annotations

import numpy as np

from formation_env.dynamics import layout as L

#: the most steps of an episode a :class:`RenderHistory` keeps (then it is decimated)
MAX_HISTORY_POINTS = 10_000


class RenderHistory:
    """The render history of one episode, bounded in memory (see the module docstring).

    ``append((state (26,), target (7,), position error [m], attitude error [deg]))`` records a
    step, as on a list; ``len()`` is the number of steps recorded. It keeps the position
    (``state[layout.P]``) and the errors of every ``stride``-th step (all steps while there
    are at most ``max_points``; the stride doubles whenever ``max_points`` points are kept) and
    the newest step's full record (:attr:`last`). :meth:`arrays` gives what a frame draws.

    Args:
        max_points: the most strided points kept, an even int >= 4 (default
            :data:`MAX_HISTORY_POINTS`): memory about 48 bytes a point.
    """

    def __init__(self, max_points: int = MAX_HISTORY_POINTS):
        if isinstance(max_points, bool) or not isinstance(max_points, int | np.integer) \
                or max_points < 4 or max_points % 2:
            raise ValueError(f"max_points must be an even int >= 4, got {max_points!r}")
        self.max_points = int(max_points)
        self.stride = 1
        self._n = 0  # steps recorded
        self._m = 0  # strided points kept
        cap = min(256, self.max_points)
        self._k = np.empty(cap, np.int64)  # their step numbers
        self._P = np.empty((cap, 3))
        self._E = np.empty((cap, 2))
        self.last = None  # the newest record (state, target, position error, attitude error)

    def __len__(self) -> int:
        return self._n

    def __repr__(self):
        return (f"RenderHistory({self._n} steps, {self._m} points kept, stride {self.stride}, "
                f"max_points={self.max_points})")

    def append(self, record) -> None:
        k = self._n
        self._n = k + 1
        self.last = record  # the env's record holds copies
        if k % self.stride:
            return
        if self._m == self.max_points:  # full: every other point (steps on twice the stride)
            keep = slice(0, self._m, 2)
            m = len(range(self._m)[keep])
            self._k[:m], self._P[:m], self._E[:m] = self._k[keep], self._P[keep], self._E[keep]
            self._m, self.stride = m, 2 * self.stride
            if k % self.stride:
                return
        if self._m == len(self._k):
            cap = min(2 * len(self._k), self.max_points)
            for name in ("_k", "_P", "_E"):
                old = getattr(self, name)
                grown = np.empty((cap, *old.shape[1:]), old.dtype)
                grown[: self._m] = old[: self._m]
                setattr(self, name, grown)
        self._k[self._m], self._P[self._m], self._E[self._m] = k, *self._point(record)
        self._m += 1

    @staticmethod
    def _point(record):
        x, _, pe, ae = record
        return np.asarray(x, dtype=float)[L.P], (float(pe), float(ae))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(step numbers (m,), positions (m, 3) [m], errors (m, 2)) of the points kept, in step
        order, the newest step last (views while it is one of them)."""
        m = self._m
        if m and self._k[m - 1] == self._n - 1:
            return self._k[:m], self._P[:m], self._E[:m]
        p, e = self._point(self.last)
        return (np.append(self._k[:m], self._n - 1), np.vstack([self._P[:m], p]),
                np.vstack([self._E[:m], e]))

    @property
    def nbytes(self) -> int:
        """The bytes of the arrays held (the bound: about 48 x ``max_points``)."""
        return self._k.nbytes + self._P.nbytes + self._E.nbytes
