"""The batched engine shared by the Gymnasium vector adapter and the SB3 VecEnv adapter.

It owns n envs' :class:`formation_env.core.State`, one random generator per env, the per-env step
counters and the time limit, all by the rules of one
:class:`~formation_env.envs.spec.AdapterSpec`. Env i of a batch produces bit for bit what a single
:class:`~formation_env.envs.formation.Formation6DOFEnv` with the same seed produces: the compiled
step treats every row independently, and start states are drawn env by env from that env's own
generator.
"""

from __future__ import annotations

import numpy as np

from formation_env import core
from formation_env.dynamics import layout as L
from formation_env.envs.spec import AdapterSpec, generator


class FormationBatch:
    """n envs over the functional core (no Gymnasium or SB3 API here).

    Args:
        spec: the shared description (configuration, time limit, seeding rule).
        num_envs: batch size n >= 1.
    """

    def __init__(self, spec: AdapterSpec, num_envs: int):
        self.num_envs = n = core.check_count(num_envs, "num_envs")
        self.spec = spec
        self.base = base = spec.core_params
        self.params = base._replace(
            model=np.ascontiguousarray(np.broadcast_to(base.model, (n, L.PARAM_SIZE)))
        )
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.seeds: list[int | None] = [None] * n
        self.state: core.State | None = None
        self.steps = np.zeros(n, dtype=np.int64)

    # --- seeding and resets ------------------------------------------------------------------
    def seed_list(self, seed) -> list[int | None]:
        """:meth:`AdapterSpec.seed_list` for this batch's n envs."""
        return self.spec.seed_list(seed, self.num_envs)

    def seed_envs(self, seed) -> None:
        """``None`` (keep each env's generator; seed unseeded ones randomly), an int (env i gets
        seed + i) or a sequence of n ints / Nones (see :meth:`seed_list`)."""
        for i, s in enumerate(self.seed_list(seed)):
            if s is not None or self.rngs[i] is None:
                self.rngs[i], self.seeds[i] = generator(s)

    def _draw(self, idx) -> core.State:
        return core.initial_from([self.rngs[i] for i in idx], self.base)

    def reset_all(self) -> core.Step:
        """Draw a start state for every env (generators already seeded)."""
        st = self._draw(range(self.num_envs))
        res = core.evaluate_initial(st, self.params)
        self.state = res.state
        self.steps[:] = 0
        return res

    def reset_rows(self, idx: np.ndarray) -> core.Step:
        """Draw start states for envs ``idx`` into the current state; the Step of those rows."""
        sub = self._draw(idx)
        res = core.evaluate_initial(sub, self.base)
        st = self.state
        x, target, held, dv = st.x.copy(), st.target.copy(), st.held.copy(), st.delta_v.copy()
        x[idx], target[idx], held[idx], dv[idx] = (res.state.x, res.state.target,
                                                   res.state.held, res.state.delta_v)
        self.state = core.State(x, target, held, dv)
        self.steps[idx] = 0
        return res

    # --- stepping ----------------------------------------------------------------------------
    def step(self, action, skip: np.ndarray | None = None):
        """Step every env; rows in ``skip`` (bool mask) get a zero action (they are about to be
        reset). Returns ``(Step, truncated)``; the state and counters are updated."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        a = core.check_action(action, self.num_envs)
        if skip is not None and skip.any():
            a = a.copy()
            a[skip] = 0.0
        res = core.step(self.state, a, self.params)
        self.state = res.state
        self.steps += 1
        return res, self.spec.truncated(self.steps)

    def plant(self):
        """The :class:`~formation_env.envs.spec.Plant` of the n envs (after a reset)."""
        if self.state is None:
            raise RuntimeError("call reset() before using the environments' state")
        return self.spec.plant(self.state)


def take(res: core.Step, rows) -> core.Step:
    """The rows ``rows`` of a Step."""
    st = res.state
    return core.Step(
        core.State(st.x[rows], st.target[rows], st.held[rows], st.delta_v[rows]),
        res.observation[rows], res.reward[rows], res.terms[rows], res.terminated[rows],
        res.reason[rows], res.is_success[rows], res.record[rows], res.action[rows],
    )
