"""The batched engine shared by the Gymnasium vector adapter and the SB3 VecEnv adapter.

It owns n envs' :class:`formation_env.core.State`, one random generator per env, the per-env step
counters and the time limit, all by the rules of one
:class:`~formation_env.envs.spec.AdapterSpec`. Env i of a batch produces bit for bit what a single
:class:`~formation_env.envs.formation.Formation6DOFEnv` with the same seed produces: the compiled
step treats every row independently, and start states are drawn env by env from that env's own
generator.

Drawing start states has a large fixed cost per call (:func:`formation_env.core.initial_from`,
about 0.4 ms, against about 5 us per state), so an auto-reset that finds an env with no start
state drawn ahead draws the next :data:`DRAW_AHEAD` start states of every such env in one call
and keeps those not used now for their next episodes. This changes no result: each env's
generator serves only its own start states, in episode order, and every row of a draw equals a
draw of that row alone.
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np
from numba import njit

from formation_env import core, pipeline
from formation_env.dynamics import layout as L
from formation_env.envs import spec as S
from formation_env.envs.spec import AdapterSpec, generator

#: Start states an auto-reset draws ahead for an env (the first for this episode) [episodes].
DRAW_AHEAD = 8
#: The step limit of the compiled counters when there is none.
_NO_LIMIT = np.iinfo(np.int64).max


class Copies(NamedTuple):
    """Fresh copies of what an adapter hands out of one step of n envs (nothing here is shared
    with the batch or with another step).

    Attributes:
        observation: (n, obs_dim) float32; reward: (n,) float64; terminated, truncated: (n,) bool.
        any_done: whether an env terminated or was truncated.
        record: (len(record info keys), n) float64, the record's info columns, one row per key
            (:data:`formation_env.envs.spec.INFO_KEYS`' first ones).
        delta_v: (n,) [m/s]; is_success: (n,) bool; x: (n, 26) states; target: (n, 7).
        masks: (len(INFO_KEYS), n) bool, all True (the ``_key`` masks of a batched info).
    """

    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    any_done: bool
    record: np.ndarray
    delta_v: np.ndarray
    is_success: np.ndarray
    x: np.ndarray
    target: np.ndarray
    masks: np.ndarray


@njit(cache=True)
def _copy_out(step, cols, steps, limit, n_keys):
    """Count the step (``steps`` += 1 in place; truncated where it reaches ``limit``) and copy
    the outputs of a step into :class:`Copies`' fields (``cols`` the record's info columns), in
    one compiled call: after the kernel, each Python-level numpy call pays for cold caches.
    ``step``: the step's arrays, a plain tuple (numba types it from its C fingerprint, a
    NamedTuple through Python code) in the order observation, reward, terminated, is_success,
    record, delta_v, x, target."""
    obs, reward, term, ok, rec, dv, x, target = step
    n = x.shape[0]
    trunc = np.empty(n, dtype=np.bool_)
    rec_t = np.empty((cols.size, n))
    any_done = False
    for i in range(n):
        steps[i] += 1
        trunc[i] = steps[i] >= limit
        any_done = any_done or term[i] or trunc[i]
        for k in range(cols.size):
            rec_t[k, i] = rec[i, cols[k]]
    return (obs.copy(), reward.copy(), term.copy(), trunc, any_done, rec_t, dv.copy(), ok.copy(),
            x.copy(), target.copy(), np.ones((n_keys, n), dtype=np.bool_))


class FormationBatch:
    """n envs over the functional core (no Gymnasium or SB3 API here), stepped through the
    :mod:`formation_env.pipeline` of their configuration (:attr:`pipeline`: the fused ideal
    step, or the navigation, actuator and dispersion models of ``scenario="realistic"``, each
    env's models drawing from a generator spawned from its own generator, so env i still equals
    a single env seeded alike).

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
        self.pipeline = pipeline.make(self.params, n)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.seeds: list[int | None] = [None] * n
        self.state: core.State | None = None
        self.steps = np.zeros(n, dtype=np.int64)
        # per env: start states (x (26,), target (7,)) of its next episodes, drawn ahead
        self._ahead: list[deque] = [deque() for _ in range(n)]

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
                self._ahead[i].clear()
            self.pipeline.seed(i, self.rngs[i])

    def _draw(self, idx, draw_ahead: int = DRAW_AHEAD) -> core.State:
        """The start states of the next episodes of envs ``idx``: those drawn ahead, else drawn
        now -- ``draw_ahead`` each for every env that has none ahead (one call for all)."""
        if any(not self._ahead[i] for i in idx):
            need = [i for i in range(self.num_envs) if not self._ahead[i]] if draw_ahead > 1 \
                else [i for i in idx if not self._ahead[i]]
            ahead = core.initial_from([self.rngs[i] for _ in range(draw_ahead) for i in need],
                                      self.base)
            for k in range(draw_ahead):  # row k len(need) + j: episode k of env need[j]
                for j, i in enumerate(need):
                    r = k * len(need) + j
                    self._ahead[i].append((ahead.x[r], ahead.target[r]))
        starts = [self._ahead[i].popleft() for i in idx]
        x = np.array([x for x, _ in starts])
        target = np.array([t for _, t in starts])
        n = len(starts)
        return core.State(x, target, np.zeros(n, dtype=np.int64), np.zeros(n),
                          np.zeros(n, dtype=np.int64))

    def reset_all(self) -> core.Step:
        """Start every env's next episode (generators already seeded; one draw for those with
        none drawn ahead: a full reset is rare, an auto-reset is not)."""
        st = self._draw(range(self.num_envs), draw_ahead=1)
        res = self.pipeline.reset_rows(range(self.num_envs), core.evaluate_initial(st, self.params))
        self.state = res.state
        self.steps[:] = 0
        return res

    def reset_rows(self, idx: np.ndarray) -> core.Step:
        """Draw start states for envs ``idx`` into the current state; the Step of those rows."""
        sub = self._draw(idx)
        res = self.pipeline.reset_rows(idx, core.evaluate_initial(sub, self.base))
        st = self.state
        x, target, held, dv = st.x.copy(), st.target.copy(), st.held.copy(), st.delta_v.copy()
        t = st.t.copy()
        x[idx], target[idx], held[idx], dv[idx], t[idx] = (
            res.state.x, res.state.target, res.state.held, res.state.delta_v, res.state.t)
        self.state = core.State(x, target, held, dv, t)
        self.steps[idx] = 0
        return res

    # --- stepping ----------------------------------------------------------------------------
    def step(self, action, skip: np.ndarray | None = None):
        """Step every env; rows in ``skip`` (a bool mask with a True, or None) get a zero action
        (they are about to be reset). Returns ``(Step, truncated)``; the state and counters are
        updated.

        The Step is the pipeline's (:meth:`formation_env.pipeline.Pipeline.step`): valid until
        the next step, so an adapter copies whatever it hands out (observations, rewards,
        flags, infos) and never keeps a reference to it past the step. The batch's state may
        live in the pipeline's buffers too: :meth:`reset_rows` replaces it, never writes it."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if skip is not None:
            action = core.check_action(action, self.num_envs).copy()
            action[skip] = 0.0
        res = self.pipeline.step(self.state, action, skip)
        self.state = res.state
        self.steps += 1
        return res, self.spec.truncated(self.steps)

    def step_copied(self, action, skip: np.ndarray | None = None) -> tuple[core.Step, Copies]:
        """:meth:`step`, and the :class:`Copies` of its outputs made in the same pass (the steps
        counted there): ``(Step, Copies)``; the Step is valid until the next step, the Copies
        are the caller's."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if skip is not None:
            action = core.check_action(action, self.num_envs).copy()
            action[skip] = 0.0
        res = self.pipeline.step(self.state, action, skip)
        st = self.state = res.state
        limit = self.spec.max_episode_steps
        arrays = (res.observation, res.reward, res.terminated, res.is_success, res.record,
                  st.delta_v, st.x, st.target)
        copies = _copy_out(arrays, RECORD_COLS, self.steps, _NO_LIMIT if limit is None else limit,
                           len(S.INFO_KEYS))
        return res, Copies(*copies)

    def plant(self):
        """The :class:`~formation_env.envs.spec.Plant` of the n envs (after a reset): the
        observed states (the measured ones under ``scenario.navigation``) and the nominal
        model."""
        if self.state is None:
            raise RuntimeError("call reset() before using the environments' state")
        return self.spec.plant(self.pipeline.observed(self.state))


#: The record's info columns (those of the record keys of :data:`spec.INFO_KEYS`, in order): the
#: columns of :attr:`Copies.record`.
RECORD_COLS = np.array([col for _, col in S.RECORD_INFO], dtype=np.int64)


def take(res: core.Step, rows) -> core.Step:
    """The rows ``rows`` of a Step."""
    st = res.state
    return core.Step(
        core.State(st.x[rows], st.target[rows], st.held[rows], st.delta_v[rows], st.t[rows]),
        res.observation[rows], res.reward[rows], res.terms[rows], res.terminated[rows],
        res.reason[rows], res.is_success[rows], res.record[rows], res.action[rows],
    )
