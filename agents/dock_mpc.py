"""A receding-horizon convex MPC of the docking task's translation, with the classical
controller's PD+ attitude law (``FormationDock6DOF-v0``).

Model: the port offset and its rate seen from the target body, z = [delta; dvel], on the
episode's LTV model (:func:`agents.dock_fuel.dock_model`: the physics core's linearisation
along the target's orbit, computed once per episode, with the target's attitude predicted by
the same reference propagation, so a held, an inertially fixed and a tumbling target are all
covered: the rotating-frame terms enter through the time-varying map of [p; v] to z). With the
chaser's attitude held (the PD+ law holds it at the docked attitude relative to the target;
the plan keeps the current one over the horizon) the force is planned in chaser body axes, the
thrusters' axes, so the actuator box is a box on the plan's variable:

    z_{k+1} = Phi_k z_k + Gam_k F_k + gam_k,   |F_k,i| <= F_max,   z_0 measured

    minimise  w_F sum ||F_k|| dt / m + w_p sum ||delta_k - delta_ref,k||^2
              + w_v sum ||dvel_k - v_ref,k||^2 + w_s sum (slacks)

with three soft constraint families (exact L1 penalties, so the program is always feasible):

* the corridor frustum as an SOC, ``||lat_k|| <= g' + tan' s_k``, tightened (g' = 0.6 gate,
  tan' of 0.9 times the half-angle), at the nodes whose reference lies inside the corridor
  and within 1.2 corridor ranges (a restriction: the env needs it only within the range);
* outside the corridor, the halfspace ``u_k . delta_k >= 1.05 R`` (u_k the reference's
  direction) keeps the node out of the corridor's reach (a convex inner approximation of
  "not within R");
* the closing-speed limit, conservatively: ``||dvel_k|| <= 0.9 v0 + k u_k . delta_k``. The
  closing speed ``-d range/dt`` is at most ``||dvel||`` and ``u . delta <= range`` for any unit
  u, so this SOC implies the env's limit (a restriction, not a linearisation).

Phase logic: the reference is the guidance field of :mod:`formation_env.task.docking_terms`
integrated over the horizon from the measured offset (the target's predicted rotation
included). Far out, it slides around a sphere toward the port axis and holds at 1.2 corridor
ranges until the chaser is inside the corridor, and the halfspaces keep the plan outside the
corridor's reach; once its nodes enter the corridor within 1.2 R the frustum binds at those
nodes and the reference flies in along the axis, its closing speed falling to the guidance's
dock_speed (3 cm/s, inside the [1, 5] cm/s gate) at the face, where the tightened frustum
narrows to 0.6 times the gate's lateral width. The program is a cvxpy ``Problem`` of
Parameters (DPP), compiled once per controller; each replan sets them and calls Clarabel.
Rows of a vector env are solved one by one. Needs the ``opt`` extra.
"""

from __future__ import annotations

import math
import time

import numpy as np

from agents.dock_controllers import DockingController, batch_of
from agents.dock_fuel import dock_model
from agents.fuel_program import require_cvxpy
from formation_env.stepping import action_of_input
from formation_env.task import docking as T
from formation_env.task import docking_terms as DT

#: The braking envelope's slope [1/s]: in the corridor the axial closing speed stays below
#: 0.7 gate_hi + BRAKING s (above the guidance's dock_speed + approach_gain s).
BRAKING = 0.02
#: Within this axial distance [m] of the face the closing speed stays above 1.5 gate_lo.
GATE_ZONE = 1.0


class _Row:
    """One env row's episode: its model, the node maps, the plan."""

    def __init__(self, model, t0: int):
        self.model = model
        self.t0 = t0  # the env step of the model's node 0
        n = model.n_steps + 1
        maps = [model.port_map(k) for k in range(n)]
        self.P = np.array([m[0] for m in maps])
        self.Pi = np.array([m[1] for m in maps])
        self.plan = np.zeros((0, 3))
        self.plan_start = 0
        self.last_t = 0


def reference(delta0, w, g: T.Geometry, rw, dt: float, speed_scale: float = 1.0):
    """The guidance field's path over len(w) - 1 steps from delta0 (3,), its speed scaled by
    ``speed_scale``: (delta (H, 3) at nodes 1..H, dvel (H, 3) there), w (H + 1, 3) the target's
    predicted rates (target body axes)."""
    H = len(w) - 1
    zeros, eye = np.zeros((1, 3)), np.eye(3)[None]
    D = np.empty((H + 1, 3))
    V = np.empty((H + 1, 3))
    D[0] = delta0
    crossed = False
    for k in range(H + 1):
        d = D[k:k + 1]
        s = T.dot(d, g.a_t[None])
        lat = d - s[:, None] * g.a_t
        ps = T.PortState(d, zeros, eye, eye, w[k:k + 1], s, lat, T.norm(lat), T.norm(d),
                         s * 0, s * 0, np.array([[1.0, 0.0, 0.0, 0.0]]), zeros, s * 0, zeros,
                         s * 0)
        crossed = crossed or (k > 0 and s[0] <= 0.0)
        if crossed:
            V[k] = V[k - 1]  # past the face (contact): fly on through it
        else:
            gd = DT.guidance(ps, g, rw)
            vc = gd.v_c[0]
            scale = max(speed_scale, min(1.0, rw.dock_speed / max(np.linalg.norm(vc), 1e-12)))
            V[k] = scale * vc - (1.0 - gd.sigma[0]) * np.cross(w[k], d[0])
        if k < H:
            D[k + 1] = D[k] + V[k] * dt
    return D[1:], V[1:]


class DockMPC:
    """Receding-horizon MPC of the translation (see the module docstring) with the PD+
    attitude law of :class:`~agents.dock_controllers.DockingController`.

    Args:
        env: a docking env (single, vector or SB3 VecEnv; its ``.batch`` is read).
        horizon: H, the plan's steps (of the env's dt).
        replan_every: env steps between replans (the plan is applied open loop in between).
        fuel_weight, position_weight, velocity_weight: w_F [per m/s], w_p [per m^2], w_v [per
            (m/s)^2]; the last node's tracking weights are ``terminal_factor`` times larger.
        soft_weight: w_s, the penalty per unit of slack [per m or m/s].
        speed_scale: the reference flies the guidance field's velocity times this (below 1:
            slower and cheaper), but never slower than the field's dock_speed (the contact
            speed stays the field's).
    """

    def __init__(self, env, horizon: int = 30, replan_every: int = 3, fuel_weight: float = 1.0,
                 position_weight: float = 1e-3, velocity_weight: float = 1.0,
                 terminal_factor: float = 10.0, soft_weight: float = 100.0,
                 speed_scale: float = 0.6, attitude_frequency: float = 0.1):
        self.env = env
        self.speed_scale = float(speed_scale)
        self.H, self.replan_every = int(horizon), int(replan_every)
        self.weights = (fuel_weight, position_weight, velocity_weight, terminal_factor,
                        soft_weight)
        self.pd = DockingController(env, attitude_frequency=attitude_frequency)
        self.dp = batch_of(env).dp
        self._rows: list[_Row | None] = []
        self.solves = self.failures = 0
        self.solve_s = 0.0
        self._build()

    def reset(self):
        self._rows = []

    @property
    def stats(self) -> dict:
        return {"solves": self.solves, "failures": self.failures, "solve_s": self.solve_s}

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(action, state)`` as SB3 policies return it (the state is read from the batch)."""
        action = self.action(batch_of(self.env)).astype(np.float32)
        if np.ndim(observation) == 1:
            action = action[0]
        return action, state

    # --- the program -----------------------------------------------------------------------
    def _build(self):
        cp = require_cvxpy()
        H, dp, g = self.H, self.dp, self.dp.geometry
        w_f, w_p, w_v, term, w_s = self.weights
        Z, F = cp.Variable((H + 1, 6)), cp.Variable((H, 3))
        sl = cp.Variable((H, 5), nonneg=True)
        p = {"z0": cp.Parameter(6), "Phi": cp.Parameter((6 * H, 6)),
             "Gam": cp.Parameter((6 * H, 3)), "gam": cp.Parameter((H, 6)),
             "refD": cp.Parameter((H, 3)), "refV": cp.Parameter((H, 3)),
             "cone_off": cp.Parameter(H, nonneg=True), "u": cp.Parameter((H, 3)),
             "hs_b": cp.Parameter(H), "gate_off": cp.Parameter(H, nonneg=True)}
        cons = [Z[0] == p["z0"], cp.abs(F) <= dp.scale[0]]
        for k in range(H):
            cons.append(Z[k + 1] == p["Phi"][6 * k:6 * k + 6] @ Z[k]
                        + p["Gam"][6 * k:6 * k + 6] @ F[k] + p["gam"][k])
        D, V = Z[1:, :3], Z[1:, 3:]
        a = g.a_t
        tan_m = math.tan(0.9 * math.atan(g.tan_c))
        s = D @ a
        ud = cp.sum(cp.multiply(p["u"], D), axis=1)
        cons += [cp.norm(D @ (np.eye(3) - np.outer(a, a)), 2, axis=1)
                 <= 0.6 * g.gate_lateral + tan_m * s + p["cone_off"] + sl[:, 0],
                 s >= -p["cone_off"] - sl[:, 0],
                 ud >= p["hs_b"] - sl[:, 1],
                 cp.norm(V, 2, axis=1) <= 0.9 * g.v0 + g.kv * ud + sl[:, 2],
                 # the braking envelope in the corridor and the gate's speed near the face
                 -(V @ a) <= 0.7 * g.gate_hi + BRAKING * s + p["cone_off"] + sl[:, 3],
                 -(V @ a) >= 1.5 * g.gate_lo - p["gate_off"] - sl[:, 4]]
        wk = np.ones(H)
        wk[-1] = term
        cost = (w_f * dp.dt / dp.mass * cp.sum(cp.norm(F, 2, axis=1))
                + w_p * cp.sum(cp.multiply(wk, cp.sum(cp.square(D - p["refD"]), axis=1)))
                + w_v * cp.sum(cp.multiply(wk, cp.sum(cp.square(V - p["refV"]), axis=1)))
                + w_s * cp.sum(sl))
        self._prob = cp.Problem(cp.Minimize(cost), cons)
        self._p, self._F = p, F

    def _set(self, row: _Row, k, ps, i):
        """Set the Parameters for row ``row`` at step k from its port state (row i of ps)."""
        H, dp, g = self.H, self.dp, self.dp.geometry
        m = row.model
        k = min(k - row.t0, m.n_steps - H)
        ltv = m.ltv
        R_r = ps.R_r[i]
        e = np.r_[R_r @ g.r_c - g.r_t, np.zeros(3)]
        P1, Pi = row.P[k + 1:k + H + 1], row.Pi[k:k + H]
        A, B, c = ltv.A[k:k + H], ltv.B[k:k + H], ltv.c[k:k + H]
        Phi = P1 @ A @ Pi
        Gam = P1 @ B @ (np.swapaxes(m.M[k:k + H], -1, -2) @ R_r)
        gam = np.einsum("kij,kj->ki", P1, c - np.einsum("kij,j->ki", A @ Pi, e)) + e
        p = self._p
        p["z0"].value = np.r_[ps.delta[i], ps.dvel[i]]
        p["Phi"].value = Phi.reshape(6 * H, 6)
        p["Gam"].value = Gam.reshape(6 * H, 3)
        p["gam"].value = gam
        refD, refV = reference(ps.delta[i], m.w[k:k + H + 1], g, dp.config.reward, dp.dt,
                               self.speed_scale)
        p["refD"].value, p["refV"].value = refD, refV
        rng = np.maximum(T.norm(refD), 1e-9)
        s = refD @ g.a_t
        lat = T.norm(refD - s[:, None] * g.a_t)
        inside = (s > 0.0) & (lat <= g.gate_lateral + s * g.tan_c)
        past = np.maximum.accumulate(s <= 0.0)  # the reference has reached the port
        p["cone_off"].value = np.where(inside & (rng <= 1.2 * g.corridor_range), 0.0, 1e3)
        p["u"].value = refD / rng[:, None]
        p["hs_b"].value = np.where(inside | past, -1e4, 1.05 * g.corridor_range)
        p["gate_off"].value = np.where((s <= GATE_ZONE) & (lat <= g.contact_radius) | past,
                                       0.0, 1e3)

    def _replan(self, row: _Row, k, ps, i):
        cp = require_cvxpy()
        self._set(row, k, ps, i)
        t0 = time.perf_counter()
        try:
            self._prob.solve(solver="CLARABEL")
            ok = self._prob.status in ("optimal", "optimal_inaccurate")
        except cp.error.SolverError:
            ok = False
        self.solve_s += time.perf_counter() - t0
        self.solves += 1
        if ok and self._F.value is not None:
            row.plan, row.plan_start = np.array(self._F.value), k
        else:
            self.failures += 1
            row.plan = np.zeros((0, 3))  # the classical force until the next replan

    # --- the law ---------------------------------------------------------------------------
    def action(self, batch) -> np.ndarray:
        """The actions (n, 6) of every env of ``batch``."""
        dp = batch.dp
        ps = batch.port_state()
        u = self.pd.input(batch.x, ps, dp)  # its torque is kept; its force is the fallback
        if len(self._rows) != batch.n:
            self._rows = [None] * batch.n
        for i in range(batch.n):
            k = int(batch.t[i])
            row = self._rows[i]
            if row is None or k == 0 or k < row.last_t:
                row = self._rows[i] = _Row(dock_model(batch.x[i], dp, dp.limit + self.H + 1), k)
            row.last_t = k
            if (k - row.plan_start) % self.replan_every == 0 or k - row.plan_start >= len(
                    row.plan):
                self._replan(row, k, ps, i)
            j = k - row.plan_start
            if 0 <= j < len(row.plan):
                u[i, :3] = row.plan[j]
        return action_of_input(u, dp.scale, dp.k)
