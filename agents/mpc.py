"""Receding-horizon convex MPC of the relative translation, PD+ on the attitude.

``python -m agents.evaluate mpc`` (beside ``pd`` and ``smc``). Every ``replan_every`` steps the
controller re-solves the fuel-optimal program of :mod:`agents.optimal` from the measured state
to the end of the episode (a shrinking horizon whose terminal set is the success ball held over
the last ``success_hold_time`` seconds), on the same LTV model (the physics core's
linearisation about the leader's orbit, computed once per episode: the leader's motion does not
depend on the follower), and applies the plan's forces open loop until the next replan:

    minimise  sum ||F_j|| T_j / m_f  +  w (sum s_p + 100 sum s_v)
    s.t.      x_{j+1} = A_j x_j + B_j F_j + c_j,   |F_j,i| <= max_force,
              ||p_j - p_d|| <= margin_p tol_p + s_p,  ||v_j|| <= margin_v tol_v + s_v
              at the interval ends in the hold window,  s >= 0.

The horizon is cut into intervals of one env step for the next ``replan_every`` steps (those
that are applied) and of ``block`` steps after that (aligned to multiples of ``block``, so
successive plans share their grid), which keeps each program at about 150 intervals. The
tolerances are tightened by ``margin_p`` / ``margin_v`` (model error, and the unconstrained
states inside the long intervals) and softened with an exact L1 penalty so that the program is
always feasible. The torque is the PD+ attitude law's (:class:`PDPlusController`); with forces
in LVLH axes the two parts do not interact.

Clarabel is an interior-point solver and takes no warm start; what carries over between
replans is the LTV model and the coarse intervals' composed matrices, built once per episode.
Needs the ``opt`` extra (cvxpy, clarabel).

Measured (default task, defaults K = 50, block = 20, margins 0.7): 20 of 20 episodes (env
seeds 1000-1009 and 100000-100009) succeed at 1.017 to 1.027 times their fuel floor (mean
1.02; PD+: 3.9), in about 2 s of one core per episode in the batched evaluation (40 programs
of ~0.04 s each, the model ~0.4 s; alone in a single env, with the PD+ attitude law's per-step
model evaluation, about 8 s). It ends anywhere inside the tightened ball (about 0.7 m from
p_d), as the floor does.
"""

from __future__ import annotations

import math

import numpy as np

from agents import optimal
from agents.controllers import ModelBasedController, PDPlusController, Plant
from formation_env.dynamics import layout as L


class _Episode:
    """One env's episode: its LTV model, clock and current plan."""

    def __init__(self, model: optimal.LTVModel, coarse, block: int):
        self.model = model
        self.coarse = coarse  # (A, B, c) of the aligned blocks [j block, (j + 1) block)
        self.block = block
        self.k = 0
        self.plan = np.zeros((0, 3))
        self.plan_start = 0
        self.solves = 0
        self.failures = 0
        self.solve_s = 0.0


class MPCController(ModelBasedController):
    """Shrinking-horizon fuel-optimal MPC (forces) with the PD+ attitude law (torques).

    Args:
        env: the env (or vector env) to control; its physical state is read at each call.
        replan_every: K, env steps between replans (the plan is applied open loop in between).
        block: length [steps] of the coarse intervals after the first K steps.
        margin_p, margin_v: the success tolerances are tightened to these fractions.
        soft_weight: penalty [m/s of delta-v] per metre of ball violation (and per cm/s).
        n_steps: the episode length [steps] (default: the env's time limit, its plant's
            ``max_episode_steps``, or ``task.max_episode_steps`` for an env without one).
        backend: ``"clarabel"`` (the conic program handed to Clarabel directly, the default:
            about twice as fast) or ``"cvxpy"`` (the same program modelled with cvxpy).
    """

    def __init__(self, env, replan_every: int = 50, block: int = 20, margin_p: float = 0.7,
                 margin_v: float = 0.7, soft_weight: float = 1.0, n_steps: int | None = None,
                 backend: str = "clarabel"):
        super().__init__(env, compensate_perturbations=True)
        optimal.require_cvxpy()
        self.replan_every, self.block = int(replan_every), int(block)
        self.margin_p, self.margin_v, self.soft_weight = margin_p, margin_v, soft_weight
        self.backend = backend
        spec = self.plant.spec
        self.config = spec.config
        if self.config.scenario.actuators.force_frame != "lvlh":
            raise ValueError("MPCController needs forces in LVLH axes (force_frame: lvlh)")
        self.n_steps = int(n_steps or spec.max_episode_steps
                           or self.config.task.max_episode_steps)
        self.transfer_tpl = optimal.Transfer.from_config(
            self.config, np.zeros(L.STATE_SIZE), np.zeros(7), self.n_steps)
        self._pd = PDPlusController(env)
        self._episodes: list[_Episode | None] = []
        self._pending_start = None

    # --- SB3 interface: episode starts reset the clocks ---------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self._pending_start = None if episode_start is None else np.asarray(episode_start)
        return super().predict(observation, state, episode_start, deterministic)

    def reset(self):
        self._episodes = []

    @property
    def stats(self) -> dict:
        eps = [e for e in self._episodes if e is not None]
        return {"solves": sum(e.solves for e in eps), "failures": sum(e.failures for e in eps),
                "solve_s": sum(e.solve_s for e in eps)}

    # --- the law --------------------------------------------------------------------------------
    def _new_episode(self, x) -> _Episode:
        model = optimal.model_for(self.config, x, self.n_steps)
        b = self.block
        nb = self.n_steps // b
        coarse = model.blocks(np.full(nb, b)) if nb else None
        return _Episode(model, coarse, b)

    def _is_new(self, i, x) -> bool:
        ep = self._episodes[i]
        if ep is None or ep.k >= self.n_steps:
            return True
        if self._pending_start is not None and i < len(self._pending_start) \
                and self._pending_start[i] and ep.k > 0:
            return True
        # a reset the caller did not announce: the leader is not where the model has it
        return float(np.linalg.norm(ep.model.leader[ep.k, L.R_L] - x[L.R_L])) > 1e3

    def _intervals(self, k):
        N, b, K = self.n_steps, self.block, self.replan_every
        end_fine = min(N, max(k + K, b * math.ceil((k + K) / b)))
        if N - end_fine < b:  # too short a tail: single steps to the end
            end_fine = N
        return end_fine

    def _replan(self, ep: _Episode, x, p_d):
        N, k = self.n_steps, ep.k
        end_fine = self._intervals(k)
        model = ep.model
        n_fine = end_fine - k
        A = [model.A[k:end_fine]]
        B = [model.B[k:end_fine]]
        c = [model.c[k:end_fine]]
        lengths = [np.ones(n_fine, dtype=int)]
        if end_fine < N and ep.coarse is not None:
            j0 = end_fine // ep.block
            j1 = N // ep.block
            A.append(ep.coarse[0][j0:j1])
            B.append(ep.coarse[1][j0:j1])
            c.append(ep.coarse[2][j0:j1])
            lengths.append(np.full(j1 - j0, ep.block))
            rest = N - j1 * ep.block
            if rest:  # the episode is not a multiple of block
                a2, b2, c2 = model.blocks([rest], start=j1 * ep.block)
                A.append(a2)
                B.append(b2)
                c.append(c2)
                lengths.append(np.array([rest]))
        A, B, c = np.concatenate(A), np.concatenate(B), np.concatenate(c)
        lengths = np.concatenate(lengths)
        steps = np.r_[0, np.cumsum(lengths)]
        tr = self.transfer_tpl
        nodes = optimal.hold_nodes_of(steps, N, tr.hold_steps, offset=k, lead=True)
        sol = optimal.solve_blocks(
            A, B, c, x[optimal.PV], lengths, model.dt, model.mass, p_d, nodes,
            tr.tol_p * self.margin_p, tr.tol_v * self.margin_v, tr.max_force,
            soft_weight=self.soft_weight, backend=self.backend)
        ep.solves += 1
        ep.solve_s += sol.solve_s
        if sol.ok:
            ep.plan = sol.forces[: max(self.replan_every, n_fine)]
            ep.plan_start = k
        else:
            ep.failures += 1
            ep.plan = np.zeros((0, 3))  # PD+ force until the next replan

    def input(self, plant: Plant) -> np.ndarray:
        n = plant.state.shape[0]
        if len(self._episodes) != n:
            self._episodes = [None] * n
        u = self._pd.input(plant)  # PD+: its torque is kept; its force is the fallback
        self._terms = self._pd._terms
        for i in range(n):
            x = plant.state[i]
            if self._is_new(i, x):
                self._episodes[i] = self._new_episode(x)
            ep = self._episodes[i]
            if ep.k % self.replan_every == 0 or ep.k - ep.plan_start >= len(ep.plan):
                self._replan(ep, x, plant.target_p[i])
            j = ep.k - ep.plan_start
            if 0 <= j < len(ep.plan):
                u[i, :3] = ep.plan[j]
            ep.k += 1
        return u
