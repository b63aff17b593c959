"""The fuel floor's model (:mod:`agents.optimal`, :mod:`agents.mpc`): the follower's relative
translation linearised along the leader's orbit, discretised with a zero-order hold per step.

:func:`linearize` takes the physics core's own linearisation, not a re-derived one: the leader's
reference orbit is propagated with the env's compiled RK4 kernel (J2 and drag as configured;
the leader's motion does not depend on the follower), and along it the Jacobian of the kernel's
derivative (:func:`formation_env.dynamics.kernel.derivative`) in the relative position and
velocity, at p = v = 0, is taken by central differences. Each step is discretised by the matrix
exponential of the augmented system [[A, B, c], [0, 0, 0]] dt, A at the step's midpoint
(:func:`expm_batch`). :class:`LTVModel` holds the result; :mod:`agents.optimal`'s docstring
gives the derivation and its checks. Kept apart from the convex programs because it needs
neither cvxpy nor Clarabel (the CW checks of the tests run without the ``opt`` extra).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formation_env.config import EnvConfig
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L

#: Finite-difference steps of the Jacobian: position [m], velocity [m/s], force [N].
EPS_P, EPS_V, EPS_F = 10.0, 0.1, 0.1
#: p, v in the state (layout.P, layout.V): the model's x.
PV = slice(13, 19)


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
    x[0, PV] = 0.0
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
    D = D.reshape(N, 25, L.STATE_SIZE)[:, :, PV]  # (N, 25, 6): d[p; v]/dt
    Ac = np.stack([(D[:, 1 + 2 * j] - D[:, 2 + 2 * j]) / (2 * eps[j]) for j in range(6)], -1)
    Bc = np.stack([(D[:, 13 + 2 * j] - D[:, 14 + 2 * j]) / (2 * EPS_F) for j in range(3)], -1)
    cc = D[:, 0]
    M = np.zeros((N, 10, 10))
    M[:, :6, :6], M[:, :6, 6:9], M[:, :6, 9] = Ac, Bc, cc
    E = expm_batch(M * dt)  # (N, 10, 10)
    return LTVModel(dt=float(dt), A=E[:, :6, :6], B=E[:, :6, 6:9], c=E[:, :6, 9],
                    leader=nodes, mass=float(prm[L.M_F]), Ac=Ac)


def episode_steps(config: EnvConfig, n_steps: int | None) -> int:
    """``n_steps``, or the task's time limit (``task.max_episode_steps``) when None."""
    return int(config.task.max_episode_steps if n_steps is None else n_steps)


def model_for(config: EnvConfig, x0, n_steps: int | None = None) -> LTVModel:
    """:func:`linearize` for an env configuration (``n_steps`` None: the task's time limit)."""
    sc = config.scenario
    return linearize(x0, sc.model_params().pack(), episode_steps(config, n_steps), sc.dt,
                     sc.substeps)
