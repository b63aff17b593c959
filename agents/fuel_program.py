"""The fuel floor's convex program (:mod:`agents.optimal`, :mod:`agents.mpc`): what a transfer
must do, the program over intervals, its cvxpy model and its solution.

:class:`Transfer` is the task's side (start, target ball, hold window, force limit);
:class:`BlockProgram` the program over intervals of composed LTV steps that
:func:`agents.optimal.solve_blocks` builds from its arguments; :func:`solve_cvxpy` models it
with cvxpy and solves it with Clarabel (the reference; :mod:`agents.fuel_clarabel` hands the
same conic program to Clarabel directly) and :func:`solution_of` turns the optimal forces of
either into a :class:`Solution`. The formulation and its checks are in :mod:`agents.optimal`'s
docstring. cvxpy and Clarabel are the optional ``opt`` extra, imported when a program is solved
(:func:`require_cvxpy` says how to install them).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from agents.ltv import PV, episode_steps
from formation_env.config import EnvConfig
from formation_env.task.hold import hold_steps

#: How to get the opt extra, for a wheel user and in a source checkout.
OPT_INSTALL = 'pip install "formation-env[opt]" (in a source checkout: pip install -e ".[opt]")'


def require_cvxpy():
    """The cvxpy module, or an ImportError saying how to install it and Clarabel."""
    try:
        import cvxpy as cp
    except ImportError as err:  # pragma: no cover - exercised without the extra
        raise ImportError(
            f"the fuel floor and the MPC baseline need cvxpy and clarabel: {OPT_INSTALL}"
        ) from err
    if "CLARABEL" not in cp.installed_solvers():  # pragma: no cover
        raise ImportError(f"cvxpy has no Clarabel solver: {OPT_INSTALL}")
    return cp


@dataclass
class Transfer:
    """What the transfer must do: from x0 = [p, v] to the ball around p_d, held at the end.

    ``hold_steps`` states at the end (the last ``hold_steps`` of the episode's states after a
    step) must have ||p - p_d|| <= tol_p and ||v|| <= tol_v.
    """

    x0: np.ndarray  # (6,)
    p_d: np.ndarray  # (3,)
    n_steps: int
    hold_steps: int
    tol_p: float
    tol_v: float
    max_force: np.ndarray  # (3,) [N] per axis

    @classmethod
    def from_config(cls, config: EnvConfig, x0, target, n_steps: int | None = None,
                    hold_time: float | None = None):
        """The env's task: the success tolerances held over the last ``success_hold_time`` s
        (or ``hold_time``) of an ``n_steps`` episode (None: the task's time limit), from the
        physical state x0 (26,)."""
        task, sc = config.task, config.scenario
        hold = task.success_hold_time if hold_time is None else hold_time
        x0 = np.asarray(x0, dtype=float)
        return cls(
            x0=x0[PV].copy(), p_d=np.asarray(target, dtype=float)[:3].copy(),
            n_steps=episode_steps(config, n_steps), hold_steps=hold_steps(hold, sc.dt),
            tol_p=float(task.success_position), tol_v=float(task.success_velocity),
            max_force=np.full(3, float(sc.actuators.max_force)),
        )


@dataclass
class Solution:
    """A solved transfer. ``forces`` (n, 3) per env step [N] (each block's force repeated);
    ``states`` (nb + 1, 6) the model's states at the block ends (``steps``: their step
    indices); ``delta_v`` [m/s] the objective (NaN unless solved)."""

    status: str
    delta_v: float
    forces: np.ndarray
    states: np.ndarray
    steps: np.ndarray
    solve_s: float
    violation: float = 0.0  # soft problems: the largest slack [m or m/s]

    @property
    def ok(self) -> bool:
        return self.status in ("optimal", "optimal_inaccurate") and np.isfinite(self.delta_v)


@dataclass
class BlockProgram:
    """The fuel-optimal program over intervals (:func:`agents.optimal.solve_blocks`'s
    arguments, as arrays): interval j lasts ``lengths[j]`` env steps with the composed
    (A[j], B[j], c[j]) and holds force F[groups[j]]; the interval ends ``hold_nodes`` must lie
    in the ball (||p - p_d|| <= tol_p, ||v|| <= tol_v), softly when ``soft_weight`` is set."""

    A: np.ndarray  # (n, 6, 6)
    B: np.ndarray  # (n, 6, 3)
    c: np.ndarray  # (n, 6)
    x0: np.ndarray  # (6,)
    lengths: np.ndarray  # (n,) float
    dt: float
    mass: float
    p_d: np.ndarray  # (3,)
    hold_nodes: np.ndarray  # (nh,) int, in 1..n
    tol_p: float
    tol_v: float
    max_force: np.ndarray  # (3,) [N]
    groups: np.ndarray  # (n,) int, the force of each interval
    soft_weight: float | None = None

    @classmethod
    def of(cls, A, B, c, x0, lengths, dt, mass, p_d, hold_nodes, tol_p, tol_v, max_force,
           groups=None, soft_weight=None):
        """The program of :func:`agents.optimal.solve_blocks`'s arguments (``groups`` None:
        one force per interval)."""
        n = len(lengths)
        return cls(np.asarray(A, dtype=float), np.asarray(B, dtype=float),
                   np.asarray(c, dtype=float), np.asarray(x0, dtype=float),
                   np.asarray(lengths, dtype=float), dt, mass, np.asarray(p_d, dtype=float),
                   np.asarray(hold_nodes, dtype=int), tol_p, tol_v,
                   np.asarray(max_force, dtype=float),
                   np.arange(n) if groups is None else np.asarray(groups, dtype=int),
                   soft_weight)

    @property
    def n(self) -> int:
        """The number of intervals."""
        return len(self.lengths)

    @property
    def n_forces(self) -> int:
        return int(self.groups.max()) + 1

    @property
    def soft(self) -> bool:
        """Whether the ball constraints carry slacks (soft, and any hold node)."""
        return self.soft_weight is not None and len(self.hold_nodes) > 0

    def weights(self) -> np.ndarray:
        """(n_forces,) the delta-v of a unit force norm held by each force [m/s per N]."""
        return np.bincount(self.groups, weights=self.lengths, minlength=self.n_forces) \
            * self.dt / self.mass


def solution_of(prog: BlockProgram, status: str, Fv, states, solve_s: float,
                violation: float = 0.0) -> Solution:
    """The :class:`Solution` of ``prog`` with forces ``Fv`` (3, n_forces) (clipped to the
    bounds) and interval-end ``states`` (n + 1, 6); ``Fv`` None: not solved (NaNs)."""
    steps = np.r_[0, np.cumsum(prog.lengths)].astype(int)
    if Fv is None:
        return Solution(status, math.nan, np.full((int(prog.lengths.sum()), 3), np.nan),
                        np.full((prog.n + 1, 6), np.nan), steps, solve_s)
    fmax = prog.max_force[:, None]
    Fv = np.clip(Fv, -fmax, fmax)
    dv = float(np.sum(prog.weights() * np.linalg.norm(Fv, axis=0)))
    forces = np.repeat(Fv[:, prog.groups].T, prog.lengths.astype(int), axis=0)
    return Solution(status, dv, forces, states, steps, solve_s, violation)


def _constraints(cp, prog: BlockProgram, X, F):
    """The dynamics, the force bounds and (the ball's) cost terms of ``prog`` on cvxpy's X
    (6, n + 1) and F (3, n_forces): (constraints, cost, slack variable or None)."""
    import scipy.sparse as sp

    n, ng = prog.n, prog.n_forces
    # the force of interval j is F[:, groups[j]]: vec(F_int) = G vec(F), G a 0/1 expansion
    G = sp.kron(sp.csr_matrix((np.ones(n), (np.arange(n), prog.groups)), shape=(n, ng)),
                sp.eye(3), format="csc")
    Abd = sp.block_diag(list(prog.A), format="csc")
    Bbd = sp.block_diag(list(prog.B), format="csc") @ G
    cons = [
        X[:, 0] == prog.x0,
        cp.vec(X[:, 1:], order="F") == Abd @ cp.vec(X[:, :-1], order="F")
        + Bbd @ cp.vec(F, order="F") + prog.c.ravel(),
        cp.abs(F) <= prog.max_force[:, None],
    ]
    cost = cp.sum(cp.multiply(prog.weights(), cp.norm(F, 2, axis=0)))
    nodes = prog.hold_nodes
    if not len(nodes):
        return cons, cost, None
    ep = cp.norm(X[0:3, nodes] - prog.p_d[:, None], 2, axis=0)
    ev = cp.norm(X[3:6, nodes], 2, axis=0)
    if prog.soft_weight is None:
        return [*cons, ep <= prog.tol_p, ev <= prog.tol_v], cost, None
    slack = cp.Variable((2, len(nodes)), nonneg=True)
    cons += [ep <= prog.tol_p + slack[0], ev <= prog.tol_v + slack[1]]
    cost = cost + prog.soft_weight * (cp.sum(slack[0]) + 100.0 * cp.sum(slack[1]))
    return cons, cost, slack


def solve_cvxpy(prog: BlockProgram, verbose: bool = False) -> Solution:
    """``prog`` modelled with cvxpy, solved with Clarabel (the reference form)."""
    cp = require_cvxpy()
    X = cp.Variable((6, prog.n + 1))
    F = cp.Variable((3, prog.n_forces))
    cons, cost, slack = _constraints(cp, prog, X, F)
    problem = cp.Problem(cp.Minimize(cost), cons)
    t0 = time.perf_counter()
    try:
        problem.solve(solver="CLARABEL", verbose=verbose)
        status = problem.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    solve_s = time.perf_counter() - t0
    if status not in ("optimal", "optimal_inaccurate") or F.value is None:
        return solution_of(prog, status, None, None, solve_s)
    viol = 0.0 if slack is None else float(np.max(slack.value, initial=0.0))
    return solution_of(prog, status, F.value, X.value.T.copy(), solve_s, viol)


def hold_nodes_of(steps, n_steps: int, hold_steps: int, offset: int = 0,
                  lead: bool = False) -> np.ndarray:
    """Indices of the interval-end states (``steps``: interval-end step counts from
    ``offset``) that lie in the hold window: the states after steps n_steps - hold_steps + 1 ..
    n_steps. ``lead``: also the last state before the window (when the intervals are longer
    than a step, so that the interval reaching into the window starts inside the ball too)."""
    first = n_steps - hold_steps + 1
    s = np.asarray(steps) + offset
    inside = (s >= first) & (np.arange(len(s)) > 0)
    if lead:
        before = np.flatnonzero((s < first) & (np.arange(len(s)) > 0))
        if len(before) and inside.any():
            inside[before[-1]] = True
    return np.flatnonzero(inside)
