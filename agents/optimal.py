"""The fuel floor of an episode: the fixed-final-time fuel-optimal transfer, as a convex program.

For a start state, a target and the leader's orbit phase, :func:`solve_transfer` finds the force
sequence of least delta-v that brings the follower's relative translation into the success box
and keeps it there over the last ``task.success_hold_time`` seconds of the episode:

    minimise    sum_k ||F_k||_2 dt / m_f                     (the env's delta-v)
    subject to  x_{k+1} = A_k x_k + B_k F_k + c_k            (LTV, zero-order hold over dt)
                |F_k,i| <= max_force                         (per axis, as the actuator)
                ||p_k - p_d||_2 <= success_position          (Euclidean ball, as the env)
                ||v_k||_2 <= success_velocity                for the last H = hold / dt states
                x_0 = [p(0), v(0)]

x = [p; v] (LVLH, m and m/s), F the force [N] in LVLH axes (``force_frame = "lvlh"``). This is
a second-order cone program; it is modelled with cvxpy and solved with Clarabel (the optional
extra: ``pip install "formation-env[opt]"``, in a checkout ``pip install -e ".[opt]"``). Its
optimum is a lower bound on the delta-v of any policy on that episode, up to the linearisation
error (see below).

The LTV model (:func:`linearize`) is the physics core's own linearisation, not a re-derived
one: the leader's reference orbit is propagated with the compiled RK4 kernel of the env (J2 and
drag as configured; the leader's motion does not depend on the follower), and along it the
Jacobian of the kernel's derivative (:func:`formation_env.dynamics.kernel.derivative`) with
respect to the relative position and velocity, at p = v = 0, is taken by central differences
(the relative translation is nearly linear in p, v over the formation's 100 m; J2 and drag
gradients included). With that Jacobian A(t), the input matrix B = dv_dot/dF (I / m_f for
LVLH forces) and the drift c(t) = dx/dt at p = v = 0 (the differential perturbation at zero
separation, zero for identical spacecraft), each step is discretised with a zero-order hold by
the matrix exponential of the augmented system [[A, B, c], [0, 0, 0]] dt, A evaluated at the
step's midpoint (the leader is propagated at half steps; :func:`expm_batch`, a vectorised
Taylor series with scaling and squaring, tested equal to ``scipy.linalg.expm``).

The env's success test also needs the attitude inside 1 deg / 0.1 deg/s; the torque costs no
delta-v and the force is in LVLH axes, so the attitude does not enter the floor.

:func:`episode_floor` and :func:`floors` compute the floor of the episodes of an evaluation and
cache them on disk (``~/.cache/formation_env/floors`` or ``$FORMATION_FLOOR_CACHE``), keyed by a
hash of the physics and task configuration and the episode length, one file per env seed.

Checks (tests/agents/test_optimal.py, benchmarks/fuel_floor.py): on a circular leader without
perturbations the model equals the Clohessy-Wiltshire transition and input matrices (1e-10),
and an out-of-plane relocation costs n z_f, the CW closed form, to 2e-6 (the finite burn's
loss); under a coarser hold (one force per 20, 10, 5, 2 s) the floor falls monotonically to the
1 s one (20 s: +0.19 %); the optimal forces, open loop in the nonlinear env with J2 and drag,
stay inside the position ball and overshoot the 1 cm/s speed bound by at most 5e-7 m/s (the
optimum rides that bound on arrival; the env's test fails by that much: linearisation error),
and with a 1 % margin they succeed for 0.05 % more delta-v.
Default task: about 0.30 m/s on the evaluation's episodes (env seeds 1000-1009), 0.33 m/s on
average over the start anomaly (0.25 to 0.47), against PD+'s 3.9 times that.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from formation_env.config import EnvConfig, make_config
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.task.hold import hold_steps

#: Bump when the formulation or the model changes: it is part of the cache key.
FLOOR_VERSION = 1
#: Finite-difference steps of the Jacobian: position [m], velocity [m/s], force [N].
EPS_P, EPS_V, EPS_F = 10.0, 0.1, 0.1
_PV = slice(13, 19)  # p, v in the state (layout.P, layout.V)


#: How to get the opt extra, for a wheel user and in a source checkout.
_OPT_INSTALL = 'pip install "formation-env[opt]" (in a source checkout: pip install -e ".[opt]")'


def _require_cvxpy():
    try:
        import cvxpy as cp
    except ImportError as err:  # pragma: no cover - exercised without the extra
        raise ImportError(
            f"the fuel floor and the MPC baseline need cvxpy and clarabel: {_OPT_INSTALL}"
        ) from err
    if "CLARABEL" not in cp.installed_solvers():  # pragma: no cover
        raise ImportError(f"cvxpy has no Clarabel solver: {_OPT_INSTALL}")
    return cp


# --- the LTV model -----------------------------------------------------------------------------
@dataclass
class LTVModel:
    """The relative translation linearised along the leader's orbit, zero-order hold per step.

    ``x_{k+1} = A[k] x_k + B[k] F_k + c[k]`` with x = [p; v] (6,) and F the LVLH force [N] held
    over step k (``t[k]`` to ``t[k] + dt``).
    """

    dt: float
    A: np.ndarray  # (N, 6, 6)
    B: np.ndarray  # (N, 6, 3)
    c: np.ndarray  # (N, 6)
    leader: np.ndarray  # (N + 1, 26) the reference states at the steps (p = v = 0)
    mass: float  # follower mass [kg]
    Ac: np.ndarray = field(repr=False, default=None)  # (N, 6, 6) the continuous Jacobians

    @property
    def n_steps(self) -> int:
        return self.A.shape[0]

    def blocks(self, lengths, start: int = 0):
        """(A, B, c) of consecutive blocks of ``lengths`` steps from step ``start``, the force
        held over each block: shapes (nb, 6, 6), (nb, 6, 3), (nb, 6)."""
        lengths = np.asarray(lengths, dtype=int)
        nb = len(lengths)
        A = np.empty((nb, 6, 6))
        B = np.empty((nb, 6, 3))
        c = np.empty((nb, 6))
        k = start
        for j, n in enumerate(lengths):
            if n == 1:
                A[j], B[j], c[j] = self.A[k], self.B[k], self.c[k]
            else:
                a, b, cc = np.eye(6), np.zeros((6, 3)), np.zeros(6)
                for i in range(k, k + n):
                    a, b, cc = self.A[i] @ a, self.A[i] @ b + self.B[i], self.A[i] @ cc + self.c[i]
                A[j], B[j], c[j] = a, b, cc
            k += n
        if k > self.n_steps:
            raise ValueError(f"blocks end at step {k}, past the model's {self.n_steps} steps")
        return A, B, c

    def propagate(self, x0, forces, start: int = 0):
        """Linear prediction (len(forces) + 1, 6) from x0 (6,) under per-step forces (n, 3)."""
        forces = np.asarray(forces, dtype=float)
        x = np.empty((len(forces) + 1, 6))
        x[0] = x0
        for i, f in enumerate(forces):
            k = start + i
            x[i + 1] = self.A[k] @ x[i] + self.B[k] @ f + self.c[k]
        return x


def expm_batch(M, terms: int = 14):
    """exp of each matrix of M (n, k, k): Taylor series with scaling and squaring, vectorised
    (scipy.linalg.expm one matrix at a time costs about 0.3 ms each; the tests hold the two
    equal to 1e-13). Accurate for the modest norms here (||M dt|| ~ 1)."""
    M = np.asarray(M, dtype=float)
    norm = float(np.max(np.abs(M).sum(-1), initial=0.0))
    s = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    X = M / 2.0**s
    E = np.broadcast_to(np.eye(M.shape[-1]), M.shape).copy()
    term = E.copy()
    for k in range(1, terms + 1):
        term = term @ X / k
        E += term
    for _ in range(s):
        E = E @ E
    return E


def _propagate_leader(x0, prm, n_half, h, substeps):
    """States (n_half + 1, 26) every ``h`` seconds, the relative translation zeroed."""
    X = np.empty((n_half + 1, L.STATE_SIZE))
    x = np.array(x0, dtype=float).reshape(1, L.STATE_SIZE)
    x[0, _PV] = 0.0
    x[0, L.W_R] = 0.0
    u = np.zeros((1, 6))
    P = np.ascontiguousarray(prm.reshape(1, L.PARAM_SIZE))
    X[0] = x[0]
    for k in range(n_half):
        kernel.rk4_batch(x, u, P, h, substeps, x)
        X[k + 1] = x[0]
    return X


def linearize(x0, prm, n_steps: int, dt: float = 1.0, substeps: int = 2) -> LTVModel:
    """The :class:`LTVModel` of ``n_steps`` steps of ``dt`` seconds from the leader's state in x0.

    ``x0`` (26,) a physical state (only its leader part is used), ``prm`` (PARAM_SIZE,) the
    packed model parameters, ``substeps`` the env's RK4 substeps per step (the leader is
    propagated at half steps with half as many, which for an even count is exactly the env's
    integration). Forces must be in LVLH axes (``force_frame = "lvlh"``).
    """
    prm = np.ascontiguousarray(np.asarray(prm, dtype=float).reshape(-1)[: L.PARAM_SIZE])
    if prm[L.FORCE_FRAME] != 0:
        raise ValueError("the fuel floor needs forces in LVLH axes (actuators.force_frame: lvlh)")
    half = max(1, substeps // 2)
    ref = _propagate_leader(x0, prm, 2 * n_steps, dt / 2.0, half)
    mid = ref[1::2]  # (N, 26) the midpoints of the steps
    nodes = ref[0::2]  # (N + 1, 26)
    N = n_steps
    # central differences of the compiled derivative in p, v (12) and F (6), plus the base point
    eps = np.r_[[EPS_P] * 3, [EPS_V] * 3]
    X = np.repeat(mid[:, None, :], 25, axis=1)  # (N, 25, 26)
    U = np.zeros((N, 25, 6))
    for j in range(6):
        X[:, 1 + 2 * j, 13 + j] += eps[j]
        X[:, 2 + 2 * j, 13 + j] -= eps[j]
    for j in range(3):
        U[:, 13 + 2 * j, j] = EPS_F
        U[:, 14 + 2 * j, j] = -EPS_F
    Xf = np.ascontiguousarray(X.reshape(-1, L.STATE_SIZE))
    Uf = np.ascontiguousarray(U.reshape(-1, 6))
    Pf = np.ascontiguousarray(np.broadcast_to(prm, (len(Xf), L.PARAM_SIZE)))
    D = np.empty_like(Xf)
    kernel.derivative_batch(Xf, Uf, Pf, D)
    D = D.reshape(N, 25, L.STATE_SIZE)[:, :, _PV]  # (N, 25, 6): d[p; v]/dt
    Ac = np.stack([(D[:, 1 + 2 * j] - D[:, 2 + 2 * j]) / (2 * eps[j]) for j in range(6)], -1)
    Bc = np.stack([(D[:, 13 + 2 * j] - D[:, 14 + 2 * j]) / (2 * EPS_F) for j in range(3)], -1)
    cc = D[:, 0]
    M = np.zeros((N, 10, 10))
    M[:, :6, :6], M[:, :6, 6:9], M[:, :6, 9] = Ac, Bc, cc
    E = expm_batch(M * dt)  # (N, 10, 10)
    return LTVModel(dt=float(dt), A=E[:, :6, :6], B=E[:, :6, 6:9], c=E[:, :6, 9],
                    leader=nodes, mass=float(prm[L.M_F]), Ac=Ac)


def _steps(config: EnvConfig, n_steps: int | None) -> int:
    """``n_steps``, or the task's time limit (``task.max_episode_steps``) when None."""
    return int(config.task.max_episode_steps if n_steps is None else n_steps)


def model_for(config: EnvConfig, x0, n_steps: int | None = None) -> LTVModel:
    """:func:`linearize` for an env configuration (``n_steps`` None: the task's time limit)."""
    sc = config.scenario
    return linearize(x0, sc.model_params().pack(), _steps(config, n_steps), sc.dt, sc.substeps)


# --- the convex program ------------------------------------------------------------------------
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
            x0=x0[_PV].copy(), p_d=np.asarray(target, dtype=float)[:3].copy(),
            n_steps=_steps(config, n_steps), hold_steps=hold_steps(hold, sc.dt),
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


def solve_blocks(A, B, c, x0, lengths, dt, mass, p_d, hold_nodes, tol_p, tol_v, max_force,
                 groups=None, soft_weight: float | None = None,
                 verbose: bool = False, backend: str = "cvxpy") -> Solution:
    """The fuel-optimal program over intervals: interval j lasts ``lengths[j]`` env steps with
    the composed (A[j], B[j], c[j]) and holds force F[groups[j]] (``groups`` None: one force per
    interval; a group spanning several intervals is a longer zero-order hold whose states are
    still constrained at every interval end). ``hold_nodes`` the indices (1..n) of the interval
    ends that must lie in the success ball. ``soft_weight`` [m/s of delta-v per m, and per
    cm/s]: the ball constraints become soft (an exact L1 penalty), so that the program is
    always feasible (the MPC's).

    ``backend``: ``"cvxpy"`` models the program with cvxpy (the reference, used for the
    floor); ``"clarabel"`` hands the same conic program to Clarabel directly
    (:func:`_solve_clarabel`), without cvxpy's compilation (about half of the time of a
    small program; the MPC's). The tests hold the two equal."""
    import scipy.sparse as sp

    if backend == "clarabel":
        return _solve_clarabel(A, B, c, x0, lengths, dt, mass, p_d, hold_nodes, tol_p, tol_v,
                               max_force, groups, soft_weight, verbose)
    if backend != "cvxpy":
        raise ValueError(f"backend must be 'cvxpy' or 'clarabel', got {backend!r}")
    cp = _require_cvxpy()
    n = len(lengths)
    lengths = np.asarray(lengths, dtype=float)
    groups = np.arange(n) if groups is None else np.asarray(groups, dtype=int)
    ng = int(groups.max()) + 1
    # the force of interval j is F[:, groups[j]]: vec(F_int) = G vec(F), G a 0/1 expansion
    G = sp.kron(sp.csr_matrix((np.ones(n), (np.arange(n), groups)), shape=(n, ng)),
                sp.eye(3), format="csc")
    X = cp.Variable((6, n + 1))
    F = cp.Variable((3, ng))
    Abd = sp.block_diag(list(A), format="csc")
    Bbd = sp.block_diag(list(B), format="csc") @ G
    cons = [
        X[:, 0] == x0,
        cp.vec(X[:, 1:], order="F") == Abd @ cp.vec(X[:, :-1], order="F")
        + Bbd @ cp.vec(F, order="F") + np.asarray(c).ravel(),
        cp.abs(F) <= np.asarray(max_force, dtype=float)[:, None],
    ]
    w = np.bincount(groups, weights=lengths, minlength=ng) * dt / mass
    cost = cp.sum(cp.multiply(w, cp.norm(F, 2, axis=0)))
    hold_nodes = np.asarray(hold_nodes, dtype=int)
    slack = None
    if len(hold_nodes):
        ep = cp.norm(X[0:3, hold_nodes] - np.asarray(p_d, dtype=float)[:, None], 2, axis=0)
        ev = cp.norm(X[3:6, hold_nodes], 2, axis=0)
        if soft_weight is None:
            cons += [ep <= tol_p, ev <= tol_v]
        else:
            slack = cp.Variable((2, len(hold_nodes)), nonneg=True)
            cons += [ep <= tol_p + slack[0], ev <= tol_v + slack[1]]
            cost = cost + soft_weight * (cp.sum(slack[0]) + 100.0 * cp.sum(slack[1]))
    prob = cp.Problem(cp.Minimize(cost), cons)
    t0 = time.perf_counter()
    try:
        prob.solve(solver="CLARABEL", verbose=verbose)
        status = prob.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    solve_s = time.perf_counter() - t0
    steps = np.r_[0, np.cumsum(lengths)].astype(int)
    if status not in ("optimal", "optimal_inaccurate") or F.value is None:
        return Solution(status, math.nan, np.full((int(lengths.sum()), 3), np.nan),
                        np.full((n + 1, 6), np.nan), steps, solve_s)
    fmax = np.asarray(max_force, dtype=float)[:, None]
    Fv = np.clip(F.value, -fmax, fmax)
    dv = float(np.sum(w * np.linalg.norm(Fv, axis=0)))
    forces = np.repeat(Fv[:, groups].T, lengths.astype(int), axis=0)
    viol = 0.0 if slack is None else float(np.max(slack.value, initial=0.0))
    return Solution(status, dv, forces, X.value.T.copy(), steps, solve_s, viol)


class _Columns(NamedTuple):
    """Where each variable of the Clarabel form starts in z, and its length ``nz``."""

    ix: int  # X, 6 (n + 1)
    jf: int  # F, 3 ng
    jt: int  # tau, ng
    js: int  # slack_p, slack_v, nh each (soft only)
    nz: int

    @classmethod
    def of(cls, n, ng, nh, soft):
        jf = 6 * (n + 1)
        jt = jf + 3 * ng
        js = jt + ng
        return cls(0, jf, jt, js, js + (2 * nh if soft else 0))


class _Rows:
    """G's triplets and h, built one row block (one cone) after the other; ``m`` the rows so
    far."""

    def __init__(self):
        self.rows, self.cols, self.vals, self.h, self.m = [], [], [], [], 0

    def put(self, r, cc, v):
        """G[m + r, cc] = v (broadcast), r relative to the current block's first row."""
        r, cc, v = np.broadcast_arrays(r, cc, v)
        self.rows.append(self.m + r.ravel())
        self.cols.append(cc.ravel())
        self.vals.append(np.asarray(v, dtype=float).ravel())

    def close(self, *h):
        """End the block with its h (its length the block's rows); returns that length."""
        h = np.concatenate([np.asarray(x, dtype=float).ravel() for x in h])
        self.h.append(h)
        self.m += len(h)
        return len(h)

    def matrix(self, nz):
        import scipy.sparse as sp

        return sp.csc_matrix((np.concatenate(self.vals),
                              (np.concatenate(self.rows), np.concatenate(self.cols))),
                             shape=(self.m, nz))


def _put_dynamics(G, z, A, B, c, x0, groups):
    """The zero cone: X_0 = x0; X_{j+1} - A_j X_j - B_j F_{g(j)} = c_j. Returns its rows."""
    n = len(groups)
    r0 = np.arange(6)
    G.put(r0, z.ix + r0, 1.0)
    j = np.arange(n)[:, None, None]
    rr = np.arange(6)[None, :, None]
    base = 6 + 6 * j + rr  # (n, 6, 1)
    G.put(base[:, :, 0], z.ix + 6 * (j[:, :, 0] + 1) + rr[:, :, 0], 1.0)
    G.put(np.broadcast_to(base, (n, 6, 6)), z.ix + 6 * j + np.arange(6)[None, None, :], -A)
    G.put(np.broadcast_to(base, (n, 6, 3)),
          z.jf + 3 * groups[:, None, None] + np.arange(3)[None, None, :], -B)
    return G.close(x0, c)


def _put_bounds(G, z, max_force, ng, nh, soft):
    """The nonnegative cone: +-F <= max_force, and -slack <= 0 when soft. Returns its rows."""
    fi = z.jf + np.arange(3 * ng)
    fmax = np.tile(np.asarray(max_force, dtype=float), ng)
    r = np.arange(3 * ng)
    G.put(r, fi, 1.0)
    G.put(r + 3 * ng, fi, -1.0)
    if not soft:
        return G.close(fmax, fmax)
    G.put(6 * ng + np.arange(2 * nh), z.js + np.arange(2 * nh), -1.0)
    return G.close(fmax, fmax, np.zeros(2 * nh))


def _put_cones(G, z, ng, hold, soft, tol_p, tol_v, p_d):
    """The second-order cones, 4 rows each: (tau_g, F_g) for each force; (tol_p + s_p, p - p_d)
    and (tol_v + s_v, v) for each hold node. Returns their count."""
    g = np.arange(ng)
    G.put(4 * g, z.jt + g, -1.0)
    G.put(4 * g[:, None] + 1 + np.arange(3), z.jf + 3 * g[:, None] + np.arange(3), -1.0)
    G.close(np.zeros(4 * ng))
    nh = len(hold)
    for k, (tol, off, ref) in enumerate(((tol_p, 0, p_d), (tol_v, 3, np.zeros(3)))):
        i = np.arange(nh)
        if soft:
            G.put(4 * i, z.js + k * nh + i, -1.0)
        G.put(4 * i[:, None] + 1 + np.arange(3), z.ix + 6 * hold[:, None] + off + np.arange(3),
              -1.0)
        hh = np.zeros((nh, 4))
        hh[:, 0] = tol
        hh[:, 1:] = -ref
        G.close(hh)
    return ng + 2 * nh


def _solve_clarabel(A, B, c, x0, lengths, dt, mass, p_d, hold_nodes, tol_p, tol_v, max_force,
                    groups=None, soft_weight=None, verbose=False) -> Solution:
    """:func:`solve_blocks`'s program in Clarabel's form min q'z s.t. G z + s = h, s in K.

    z = [X (6 (n + 1)), F (3 ng), tau (ng), slack_p (nh), slack_v (nh)] (the slacks only when
    soft); tau_g >= ||F_g|| the epigraph of each norm."""
    import clarabel
    import scipy.sparse as sp

    n = len(lengths)
    lengths = np.asarray(lengths, dtype=float)
    groups = np.arange(n) if groups is None else np.asarray(groups, dtype=int)
    ng = int(groups.max()) + 1
    hold = np.asarray(hold_nodes, dtype=int)
    nh = len(hold)
    soft = soft_weight is not None and nh > 0
    z = _Columns.of(n, ng, nh, soft)
    w = np.bincount(groups, weights=lengths, minlength=ng) * dt / mass
    q = np.zeros(z.nz)
    q[z.jt:z.js] = w
    if soft:
        q[z.js:z.js + nh] = soft_weight
        q[z.js + nh:] = 100.0 * soft_weight
    G = _Rows()
    cones = [clarabel.ZeroConeT(_put_dynamics(G, z, A, B, c, x0, groups)),
             clarabel.NonnegativeConeT(_put_bounds(G, z, max_force, ng, nh, soft))]
    cones += [clarabel.SecondOrderConeT(4)] * _put_cones(G, z, ng, hold, soft, tol_p, tol_v,
                                                        np.asarray(p_d, dtype=float))
    settings = clarabel.DefaultSettings()
    settings.verbose = bool(verbose)
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix((z.nz, z.nz)), q, G.matrix(z.nz),
                                    np.concatenate(G.h), cones, settings)
    sol = solver.solve()
    solve_s = time.perf_counter() - t0
    return _clarabel_solution(sol, z, w, groups, lengths, max_force, soft, solve_s)


def _clarabel_solution(sol, z, w, groups, lengths, max_force, soft, solve_s) -> Solution:
    """The :class:`Solution` of a Clarabel result (forces clipped to the bounds, as cvxpy's)."""
    n = len(lengths)
    status = str(sol.status)
    steps = np.r_[0, np.cumsum(lengths)].astype(int)
    if status not in ("Solved", "AlmostSolved"):
        return Solution(status, math.nan, np.full((int(lengths.sum()), 3), np.nan),
                        np.full((n + 1, 6), np.nan), steps, solve_s)
    x = np.asarray(sol.x)
    fm = np.asarray(max_force, dtype=float)[:, None]
    Fv = np.clip(x[z.jf:z.jt].reshape(-1, 3).T, -fm, fm)
    dv = float(np.sum(w * np.linalg.norm(Fv, axis=0)))
    forces = np.repeat(Fv[:, groups].T, lengths.astype(int), axis=0)
    viol = float(np.max(x[z.js:], initial=0.0)) if soft else 0.0
    return Solution("optimal" if status == "Solved" else "optimal_inaccurate", dv, forces,
                    x[:z.jf].reshape(n + 1, 6), steps, solve_s, viol)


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


def solve_transfer(model: LTVModel, tr: Transfer, block: int = 1, verbose: bool = False,
                   tol_scale: float = 1.0) -> Solution:
    """The fuel floor of ``tr`` on ``model``: one force per ``block`` env steps (1: the env's
    own zero-order hold; larger: a coarser control discretisation for the convergence study,
    a subset of the 1-step controls, so its optimum is never lower). The states are the env's,
    one per step, every one in the hold window constrained. ``tol_scale`` shrinks the
    tolerances (a margin)."""
    N = tr.n_steps
    if N > model.n_steps:
        raise ValueError(f"the transfer needs {N} steps, the model has {model.n_steps}")
    lengths = np.ones(N, dtype=int)
    groups = np.arange(N) // int(block)
    steps = np.arange(N + 1)
    nodes = hold_nodes_of(steps, N, tr.hold_steps)
    return solve_blocks(model.A[:N], model.B[:N], model.c[:N], tr.x0, lengths, model.dt,
                        model.mass, tr.p_d, nodes, tr.tol_p * tol_scale, tr.tol_v * tol_scale,
                        tr.max_force, groups=groups, verbose=verbose)


# --- episodes --------------------------------------------------------------------------------
def episode_start(config: EnvConfig, seed: int):
    """(x0 (26,), target (7,)) of the episode an env reset with ``seed`` starts (the adapters'
    seeding rule, :meth:`formation_env.envs.spec.AdapterSpec.start`)."""
    from formation_env.envs.spec import AdapterSpec

    st = AdapterSpec(config).start(int(seed))
    return st.x[0].copy(), st.target[0].copy()


def fuel_floor(config: EnvConfig, x0, target, n_steps: int | None = None,
               block: int = 1, hold_time: float | None = None, tol_scale: float = 1.0):
    """(Solution, LTVModel, Transfer) of the fuel-optimal transfer of one episode of
    ``n_steps`` steps (None: the task's time limit)."""
    n_steps = _steps(config, n_steps)
    model = model_for(config, x0, n_steps)
    tr = Transfer.from_config(config, x0, target, n_steps, hold_time)
    return solve_transfer(model, tr, block, tol_scale=tol_scale), model, tr


#: Fields of ``scenario`` and ``task`` that cannot change the floor, left out of its cache key:
#: the floor is in physical forces (the action map's exponent does not enter), the torque costs
#: no delta-v, and the program neither judges the attitude nor ends the episode early. A
#: formulation that reads one of these must take it out of here (and bump FLOOR_VERSION).
FLOOR_IGNORES = {
    "scenario": {"actuators": ("action_exponent", "max_torque")},
    "task": ("max_episode_steps",  # enters as n_steps (so keys from before it existed hold)
             "keep_out_radius", "escape_radius", "max_rate", "success_attitude_deg",
             "success_rate_deg"),
}


def config_key(config: EnvConfig, n_steps: int) -> str:
    """Hash of what the floor depends on: physics, task, episode length, formulation, less the
    fields of :data:`FLOOR_IGNORES` (configs differing only there share their floors)."""
    d = config.to_dict()
    for name in FLOOR_IGNORES["scenario"]["actuators"]:
        d["scenario"]["actuators"].pop(name, None)
    for name in FLOOR_IGNORES["task"]:
        d["task"].pop(name, None)
    blob = json.dumps({"scenario": d["scenario"], "task": d["task"], "n_steps": int(n_steps),
                       "version": FLOOR_VERSION}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def cache_dir(cache: str | os.PathLike | None = None) -> Path:
    """The floor cache folder: ``cache``, else ``$FORMATION_FLOOR_CACHE``, else
    ``~/.cache/formation_env/floors``."""
    if cache is not None:
        return Path(cache)
    env = os.environ.get("FORMATION_FLOOR_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "formation_env" / "floors"


def episode_floor(config: EnvConfig, seed: int, x0=None, target=None,
                  n_steps: int | None = None, cache=None) -> dict:
    """The floor of the ``n_steps`` episode (None: the task's time limit) of env seed ``seed``
    (its start drawn from the seed unless x0 and target are given), from the cache when it
    holds the same start, else solved and stored. Returns ``{"seed", "delta_v", "status",
    "solve_s", "cached"}`` (delta_v NaN when the transfer is infeasible, e.g. episodes too short
    to reach the target)."""
    if x0 is None or target is None:
        x0, target = episode_start(config, seed)
    x0, target = np.asarray(x0, dtype=float), np.asarray(target, dtype=float)
    n_steps = _steps(config, n_steps)
    folder = cache_dir(cache) / config_key(config, n_steps)
    path = folder / f"seed_{int(seed)}.json"
    if path.is_file():
        try:
            rec = json.loads(path.read_text())
            if (np.allclose(rec["x0"], x0, rtol=0, atol=1e-9)
                    and np.allclose(rec["target"], target, rtol=0, atol=1e-12)):
                dv = rec["delta_v"]
                return {"seed": int(seed), "delta_v": math.nan if dv is None else float(dv),
                        "status": rec["status"], "solve_s": rec["solve_s"], "cached": True}
        except (OSError, ValueError, KeyError):
            pass
    hold = hold_steps(config.task.success_hold_time, config.scenario.dt)
    if n_steps < hold + 1:  # the start must lie in the ball: not the task's
        return {"seed": int(seed), "delta_v": math.nan, "solve_s": 0.0, "cached": False,
                "status": f"infeasible: {n_steps} steps, not more than the {hold}-step hold"}
    sol, _, _ = fuel_floor(config, x0, target, n_steps)
    rec = {"seed": int(seed), "delta_v": sol.delta_v if sol.ok else None, "status": sol.status,
           "solve_s": round(sol.solve_s, 3), "x0": x0.tolist(), "target": target.tolist(),
           "n_steps": int(n_steps), "version": FLOOR_VERSION}
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(rec))
        tmp.replace(path)
    except OSError:
        pass  # a read-only cache: the floor is still returned
    return {"seed": int(seed), "delta_v": sol.delta_v if sol.ok else math.nan,
            "status": sol.status, "solve_s": sol.solve_s, "cached": False}


def floors(config: EnvConfig, seeds, starts=None, n_steps: int | None = None,
           cache=None, progress=None) -> list[dict]:
    """:func:`episode_floor` for each seed (``starts``: optional (x0, target) pairs)."""
    out = []
    for i, s in enumerate(seeds):
        x0, tg = (None, None) if starts is None else starts[i]
        out.append(episode_floor(config, s, x0, tg, n_steps, cache))
        if progress:
            progress(i, out[-1])
    return out


# --- checking a plan in the nonlinear env ------------------------------------------------------
def replay(config: EnvConfig, seed: int, forces, x0=None, n_steps: int | None = None) -> dict:
    """Apply ``forces`` (n, 3) [N, LVLH] open loop in the nonlinear env (episode of ``seed``, or
    started from x0), the attitude held by the PD+ attitude law (its torque alone; it costs no
    delta-v). Returns the env's outcome and the misses over the hold window: ``success``,
    ``delta_v``, ``max_position_error`` / ``max_speed`` over the last hold steps, the final
    errors, ``termination``."""
    import gymnasium as gym

    import formation_env  # noqa: F401
    from agents.controllers import PDPlusController

    forces = np.asarray(forces, dtype=float)
    n = len(forces) if n_steps is None else n_steps
    env = gym.make("Formation6DOF-v0", scenario=config, task={"max_episode_steps": int(n)})
    pd = PDPlusController(env)
    _, info = env.reset(seed=int(seed), options=None if x0 is None else {"state": x0})
    hold = hold_steps(config.task.success_hold_time, config.scenario.dt)
    plant = env.unwrapped.plant
    pe, sp, ae, re = [], [], [], []
    for k in range(n):
        torque = pd.input(pd.plant())[0, 3:]
        action = plant.action_of(np.r_[forces[k], torque])  # the env's map, its exponent too
        _, _, terminated, truncated, info = env.step(action)
        pe.append(info["position_error"])
        sp.append(info["velocity_error"])
        ae.append(info["attitude_error"])
        re.append(info["rate_error"])
        if terminated or truncated:
            break
    env.close()
    pe, sp = np.array(pe), np.array(sp)
    return {
        "success": bool(info["is_success"]), "delta_v": float(info["delta_v"]),
        "termination": info["termination"], "steps": len(pe),
        "max_position_error": float(pe[-hold:].max()), "max_speed": float(sp[-hold:].max()),
        "max_attitude_error": float(np.max(ae[-hold:])), "max_rate": float(np.max(re[-hold:])),
        "final_position_error": float(pe[-1]), "final_speed": float(sp[-1]),
        "position_error": pe, "speed": sp,
    }


def default_config() -> EnvConfig:
    return make_config("default")
