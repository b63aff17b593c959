"""The docking task's linear model and the episode's fuel floor (``FormationDock6DOF-v0``).

Model (:func:`dock_model`, shared with :mod:`agents.dock_mpc`): the chaser's relative
translation x = [p; v] (LVLH) on the physics core's own LTV linearisation along the target's
orbit (:func:`agents.ltv.linearize`, zero-order hold per 1 s step, forces taken in LVLH axes:
the force frame of the packed parameters is switched to LVLH for the Jacobian only). The
target's attitude along the episode is the reference propagation's (the compiled RK4 kernel
propagates the target's attitude with its orbit: held on LVLH, inertially fixed or tumbling,
it does not depend on the chaser), so the port offset and its rate seen from the target body
are linear in x at every node k (the chaser held at the docked attitude):

    delta_k = M_k p_k + d,   dvel_k = M_k v_k - w_k x (M_k p_k),   M_k = R_lb,k^T,
    d = R(q_dock) r_c - r_t.

Floor (:func:`floor_at`, :func:`episode_floor`): for an arrival step N (contact during step
N, between nodes N and N + 1), the convex program

    minimise    sum_{k<=N} ||F_k|| dt / m                (the env's delta-v metric)
    subject to  x_{k+1} = A_k x_k + B_k F_k + c_k,  x_0 the episode's start
                ||F_k|| <= sqrt(3) F_max                 (relaxation of the body-axes box)
                ||delta_k|| <= rho_k + eps               (relaxation of the speed limit)
                corridor SOC at the nodes with rho_k + eps <= corridor_range
                s_N >= -eps, s_{N+1} <= eps,  approach_N, approach_{N+1} in the widened gate

is a *relaxation* of the env's constraints on this model: every trajectory that docks at step
N satisfies it (up to the linearisation error and the attitude slack below), so its optimum is
a lower bound of any policy's delta-v for that arrival step. What is relaxed, exactly:

* the force box: any chaser attitude is allowed, so the box in body axes becomes the ball of
  its corners (the torque limit on turning is dropped);
* the closing-speed limit ``-d range/dt <= v0 + k range`` (non-convex) enters only through the
  ranges it implies: from contact (range <= gate_lateral) backward, ``range(t) <= rho(t) =
  e^{k tau} g + v0 (e^{k tau} - 1) / k``, tau = (N + 1) dt - t, a ball about the port at every
  node (and the escape range);
* the corridor / keep-out union (non-convex): the corridor frustum (an SOC) is imposed only at
  the nodes that rho_k puts inside the corridor's reach for *any* feasible trajectory; elsewhere
  neither the corridor nor the keep-out is imposed (the keep-out sphere lies inside the
  corridor's reach for the defaults, so it is covered where the corridor binds);
* the contact gate: the crossing lies between nodes N and N + 1 (s_N >= 0 >= s_{N+1}); the
  lateral gate only through the corridor at node N; the axial speed at the crossing is
  interpolated between the two nodes, so each node's is bounded by the gate widened by one
  step of the largest acceleration (sqrt(3) F_max / m) and the chaser's gate rate times |r_c|;
* the chaser's attitude: the port offset is taken at the docked attitude; an error theta moves
  the chaser's port by at most |r_c| 2 sin(theta / 2) = eps, added to every bound (theta the
  larger of the start attitude error and the gate's: a policy whose attitude strays further
  inside the corridor's reach is not covered).

The arrival step is not known: :func:`episode_floor` solves a grid of arrival steps (from the
fastest the speed limit allows to the time limit) and takes the best; :func:`floor_at` gives
the floor of one arrival step (the one to hold a policy's delta-v against). The program is
modelled with cvxpy and solved with Clarabel (the ``opt`` extra).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from agents.fuel_program import require_cvxpy
from agents.ltv import LTVModel, linearize
from formation_env.dynamics import layout as L
from formation_env.task import docking as T


def skew(w):
    """The cross-product matrices (..., 3, 3) of vectors w (..., 3)."""
    z = np.zeros(w.shape[:-1])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


@dataclass
class DockModel:
    """The LTV model of an episode and the target's frame at its nodes (see the module
    docstring): ``ltv`` (N steps), M (N + 1, 3, 3) = R_lb^T (LVLH -> target body), w (N + 1, 3)
    the target's rate relative to LVLH (target body axes), d (3,) the docked port offset."""

    ltv: LTVModel
    M: np.ndarray
    w: np.ndarray
    d: np.ndarray

    @property
    def n_steps(self) -> int:
        return self.ltv.n_steps

    def to_port(self, k, X):
        """(delta, dvel) (n, 3) of LVLH states X (n, 6) at nodes k (n,)."""
        M, w = self.M[k], self.w[k]
        pb = T.mv(M, X[:, :3])
        return pb + self.d, T.mv(M, X[:, 3:]) - T.cross(w, pb)

    def port_map(self, k):
        """The 6x6 map P_k of [p; v] to [delta - d; dvel] at node k, and its inverse."""
        M, S = self.M[k], skew(self.w[k])
        P = np.zeros((6, 6))
        P[:3, :3], P[3:, :3], P[3:, 3:] = M, -S @ M, M
        Pi = np.zeros((6, 6))
        Pi[:3, :3], Pi[3:, :3], Pi[3:, 3:] = M.T, M.T @ S, M.T
        return P, Pi


def dock_model(x0, dp, n_steps: int) -> DockModel:
    """The :class:`DockModel` of ``n_steps`` steps from the physical state x0 (26,) (its
    target part) for DockParams ``dp``."""
    prm = np.array(dp.model[0], dtype=float)
    prm[L.FORCE_FRAME] = L.FRAME_LVLH  # the Jacobian in LVLH forces; the attitude enters below
    ltv = linearize(x0, prm, n_steps, dp.dt, dp.substeps)
    g = dp.geometry
    rows = np.ascontiguousarray(np.repeat(dp.model, ltv.leader.shape[0], 0))
    R_lb, w = T.target_frame(ltv.leader, rows, g.lvlh)
    M = np.ascontiguousarray(np.swapaxes(R_lb, -1, -2))
    d = T.dcm(g.q_dock) @ g.r_c - g.r_t
    return DockModel(ltv, M, np.array(w), d)


# --- the floor ------------------------------------------------------------------------------
@dataclass
class DockFloor:
    """The floor of one arrival step ``n_arrive`` (contact during step N = n_arrive - 1):
    ``delta_v`` [m/s] (NaN unless solved), ``forces`` (N + 1, 3) LVLH [N], ``states``
    (N + 2, 6) LVLH, ``delta``/``dvel`` (N + 2, 3) the port offset and its rate, ``rho``
    (N + 1,) the range bounds, ``corridor`` (N + 1,) bool the nodes held in the corridor,
    ``eps`` the attitude slack [m], ``status``, ``solve_s``."""

    n_arrive: int
    status: str
    delta_v: float
    forces: np.ndarray
    states: np.ndarray
    delta: np.ndarray
    dvel: np.ndarray
    rho: np.ndarray
    corridor: np.ndarray
    eps: float
    solve_s: float

    @property
    def ok(self) -> bool:
        return self.status in ("optimal", "optimal_inaccurate") and math.isfinite(self.delta_v)


def range_bounds(n_arrive: int, g: T.Geometry, dt: float, eps: float = 0.0) -> np.ndarray:
    """rho_k + eps (n_arrive,), k = 0 .. n_arrive - 1: the largest range at node k of a
    trajectory that meets the port within gate_lateral at time n_arrive dt and never breaks the
    closing-speed limit (capped at the escape range)."""
    tau = (n_arrive - np.arange(n_arrive)) * dt
    grow = np.exp(g.kv * tau)
    rho = grow * g.gate_lateral + (g.v0 * tau if g.kv == 0.0 else g.v0 * (grow - 1.0) / g.kv)
    return np.minimum(rho + eps, g.escape)


def fastest_arrival(range0: float, g: T.Geometry, dt: float) -> int:
    """The fewest steps to contact from ``range0`` under the closing-speed limit."""
    if g.kv == 0.0:
        t = (range0 - g.gate_lateral) / g.v0
    else:
        t = math.log((g.v0 + g.kv * range0) / (g.v0 + g.kv * g.gate_lateral)) / g.kv
    return max(1, math.ceil(t / dt))


def attitude_slack(x0, dp) -> float:
    """eps = |r_c| 2 sin(theta / 2), theta the larger of x0's attitude error and the gate's."""
    g = dp.geometry
    theta = float(T.rotvec(T.quat_error(g.q_dock, x0[None, L.Q_R]))[1][0])
    theta = max(theta, g.gate_attitude)
    return float(np.linalg.norm(g.r_c) * 2.0 * math.sin(theta / 2.0))


def _gate_widening(dp) -> float:
    g = dp.geometry
    a_max = math.sqrt(3.0) * dp.scale[0] / dp.mass + 1e-3  # thrust + a margin for the drift
    return a_max * dp.dt + float(np.linalg.norm(g.r_c)) * g.gate_rate


def _program(cp, model: DockModel, x0, n_arrive, dp, eps):
    """(problem, X, F, rho, corridor) of the floor for contact during step n_arrive - 1."""
    import scipy.sparse as sp

    g, N1 = dp.geometry, n_arrive  # N1 = N + 1 forces, N + 2 nodes
    ltv = model.ltv
    X = cp.Variable((N1 + 1, 6))
    F = cp.Variable((N1, 3))
    Abd = sp.block_diag(list(ltv.A[:N1]), format="csc")
    Bbd = sp.block_diag(list(ltv.B[:N1]), format="csc")
    Mbd = sp.block_diag([np.hstack([m, np.zeros((3, 3))]) for m in model.M[:N1 + 1]],
                        format="csc")
    cons = [X[0] == x0,
            cp.vec(X[1:], order="C") == Abd @ cp.vec(X[:-1], order="C")
            + Bbd @ cp.vec(F, order="C") + ltv.c[:N1].ravel(),
            cp.norm(F, 2, axis=1) <= math.sqrt(3.0) * dp.scale[0]]
    D = cp.reshape(Mbd @ cp.vec(X, order="C"), (N1 + 1, 3), order="C") + model.d[None, :]
    rho = range_bounds(N1, g, dp.dt, eps)
    cons.append(cp.norm(D[:N1], 2, axis=1) <= rho)
    corridor = rho <= g.corridor_range
    idx = np.flatnonzero(corridor)
    a = g.a_t
    lat_proj = np.eye(3) - np.outer(a, a)
    if len(idx):
        s = D[idx] @ a
        cons += [cp.norm(D[idx] @ lat_proj, 2, axis=1)
                 <= g.gate_lateral + eps / math.cos(math.atan(g.tan_c)) + g.tan_c * s,
                 s >= -eps]
    cons += _terminal(cp, model, X, D, N1, dp, eps)
    cost = cp.sum(cp.norm(F, 2, axis=1)) * dp.dt / dp.mass
    return cp.Problem(cp.Minimize(cost), cons), X, F, rho, corridor


def _terminal(cp, model: DockModel, X, D, N1, dp, eps):
    """The crossing between nodes N = N1 - 1 and N1 and the widened speed gate there."""
    g = dp.geometry
    a = g.a_t
    wide = _gate_widening(dp)
    cons = [D[N1 - 1] @ a >= -eps, D[N1] @ a <= eps]
    for k in (N1 - 1, N1):
        P, _ = model.port_map(k)
        approach = -(a @ P[3:]) @ X[k]
        cons += [approach >= g.gate_lo - wide, approach <= g.gate_hi + wide]
    return cons


def floor_at(model: DockModel, x0, n_arrive: int, dp, eps: float | None = None,
             verbose: bool = False) -> DockFloor:
    """The :class:`DockFloor` of contact during step ``n_arrive - 1`` (an episode of
    ``n_arrive`` steps) from the physical start x0 (26,)."""
    cp = require_cvxpy()
    if n_arrive + 1 > model.n_steps + 1:
        raise ValueError(f"arrival step {n_arrive} needs {n_arrive + 1} model steps, the model "
                         f"has {model.n_steps}")
    eps = attitude_slack(x0, dp) if eps is None else float(eps)
    prob, X, F, rho, corridor = _program(cp, model, x0[L.P.start:L.V.stop], n_arrive, dp, eps)
    t0 = time.perf_counter()
    try:
        prob.solve(solver="CLARABEL", verbose=verbose)
        status = prob.status
    except cp.error.SolverError as err:
        status = f"solver_error: {err}"
    solve_s = time.perf_counter() - t0
    n1 = n_arrive
    if status not in ("optimal", "optimal_inaccurate") or F.value is None:
        nan3 = np.full((n1 + 1, 3), np.nan)
        return DockFloor(n1, status, math.nan, np.full((n1, 3), np.nan),
                         np.full((n1 + 1, 6), np.nan), nan3, nan3, rho, corridor, eps, solve_s)
    Xv, Fv = X.value, F.value
    dv = float(np.linalg.norm(Fv, axis=1).sum() * dp.dt / dp.mass)
    delta, dvel = model.to_port(np.arange(n1 + 1), Xv)
    return DockFloor(n1, status, dv, Fv, Xv, delta, dvel, rho, corridor, eps, solve_s)


def arrival_grid(x0, dp, points: int = 6, limit: int | None = None) -> np.ndarray:
    """``points`` arrival steps from the fastest the speed limit allows to the time limit."""
    limit = dp.limit if limit is None else int(limit)
    g = dp.geometry
    r0 = float(np.linalg.norm(np.asarray(T.port_state(
        x0[None], dp.model, g).delta[0])))
    lo = min(fastest_arrival(r0, g, dp.dt) + 1, limit)
    return np.unique(np.linspace(lo, limit, max(1, points)).round().astype(int))


def episode_floor(x0, dp, points: int = 6, limit: int | None = None, model=None,
                  arrivals=None) -> tuple[DockFloor, list[DockFloor], DockModel]:
    """(best, every floor of the grid, model) of the episode from x0 (26,): the floor over a
    grid of arrival steps (:func:`arrival_grid`, or ``arrivals``), the best one first."""
    arrivals = arrival_grid(x0, dp, points, limit) if arrivals is None else arrivals
    arrivals = np.asarray(arrivals, dtype=int)
    if model is None:
        model = dock_model(x0, dp, int(arrivals.max()) + 1)
    out = [floor_at(model, x0, int(n), dp) for n in arrivals]
    ok = [f for f in out if f.ok]
    if not ok:
        return out[-1], out, model
    return min(ok, key=lambda f: f.delta_v), out, model
