"""The batched engine shared by the Gymnasium vector adapter and the SB3 VecEnv adapter.

It owns n envs' :class:`formation_env.core.State`, one random generator per env (env i seeded
with seed + i, as ``gymnasium.make_vec`` seeds its sub-envs), the per-env step counters, and
builds batched info dicts in the layout of ``gymnasium.vector.SyncVectorEnv``. Env i of a batch
produces bit for bit what a single :class:`~formation_env.envs.formation.Formation6DOFEnv` with
the same seed produces: the compiled step treats every row independently, and start states are
drawn env by env from that env's own generator.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from formation_env import core
from formation_env.config import EnvConfig
from formation_env.dynamics import layout as L

_TERM_KEYS = tuple("reward_" + name for name in core.TERM_NAMES)
_SCALAR_KEYS = (
    *((k, core.R_TERMS0 + j) for j, k in enumerate(_TERM_KEYS)),
    ("position_error", core.R_POS_ERR),
    ("velocity_error", core.R_VEL_ERR),
    ("attitude_error", core.R_ATT_ERR),
    ("rate_error", core.R_RATE_ERR),
    ("distance_to_leader", core.R_DIST_LEADER),
)
_REASON_TABLE = np.array([core.reason_names(c) for c in range(16)], dtype=object)


class FormationBatch:
    """n envs over the functional core (no Gymnasium or SB3 API here).

    Args:
        config: the environment configuration.
        num_envs: batch size n >= 1.
        max_episode_steps: time limit [steps] (``None``: no limit).
    """

    def __init__(self, config: EnvConfig, num_envs: int, max_episode_steps: int | None):
        num_envs = core.check_count(num_envs, "num_envs")
        max_episode_steps = core.check_count(max_episode_steps, "max_episode_steps", optional=True)
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.config = config
        self.base = base = core.make_params(config)
        self.params = base._replace(
            model=np.ascontiguousarray(np.broadcast_to(base.model, (n, L.PARAM_SIZE)))
        )
        self.rngs: list[np.random.Generator | None] = [None] * n
        self.seeds: list[int | None] = [None] * n
        self.state: core.State | None = None
        self.steps = np.zeros(n, dtype=np.int64)

    # --- seeding and resets ------------------------------------------------------------------
    def seed_list(self, seed) -> list[int | None]:
        """The validated per-env seeds of ``seed``: ``None`` (n Nones), an int >= 0 (env i gets
        seed + i) or a sequence of n ints >= 0 / Nones; else TypeError / ValueError."""
        n = self.num_envs
        allowed = f"an int >= 0, a list of num_envs = {n} ints (or Nones), or None"
        if seed is None:
            return [None] * n
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool | np.bool_):
            if seed < 0:
                raise ValueError(f"seed must be {allowed}, got {seed}")
            return [int(seed) + i for i in range(n)]
        if isinstance(seed, str | bytes | Mapping) or not isinstance(seed, Iterable):
            raise TypeError(
                f"seed must be {allowed}, got {type(seed).__name__} {core._short(seed)}"
            )
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"a list of seeds must have num_envs = {n} entries, got {len(seeds)}")
        return [core.check_seed(s, f"seed[{i}]") for i, s in enumerate(seeds)]

    def seed_envs(self, seed) -> None:
        """``None`` (keep each env's generator; seed unseeded ones randomly), an int (env i gets
        seed + i) or a sequence of n ints / Nones (see :meth:`seed_list`)."""
        seeds = self.seed_list(seed)
        for i, s in enumerate(seeds):
            if s is not None or self.rngs[i] is None:
                self.rngs[i], self.seeds[i] = seeding.np_random(s)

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
        if self.max_episode_steps is None:
            trunc = np.zeros(self.num_envs, dtype=np.bool_)
        else:
            trunc = self.steps >= self.max_episode_steps
        return res, trunc


def batch_info(n: int, rows, res: core.Step) -> dict[str, Any]:
    """Infos of ``res`` (a Step whose rows are envs ``rows``, or all n envs when ``rows`` is
    None) in SyncVectorEnv's layout: each key an (n, ...) array with a ``_key`` bool mask."""
    st, rec = res.state, res.record
    if rows is None:
        cols = rec.T.copy()  # one copy; each column a contiguous row of it
        masks = np.ones((len(_SCALAR_KEYS) + 5, n), dtype=np.bool_)
        info = {}
        for k, (key, col) in enumerate(_SCALAR_KEYS):
            info[key], info["_" + key] = cols[col], masks[k]
        k = len(_SCALAR_KEYS)
        info["delta_v"], info["_delta_v"] = st.delta_v.copy(), masks[k]
        info["is_success"], info["_is_success"] = res.is_success.copy(), masks[k + 1]
        info["termination"], info["_termination"] = _REASON_TABLE[res.reason], masks[k + 2]
        info["state"], info["_state"] = st.x.copy(), masks[k + 3]
        info["target"], info["_target"] = st.target.copy(), masks[k + 4]
        return info
    mask = np.zeros(n, dtype=np.bool_)
    mask[rows] = True
    info = {}

    def put(key, values, dtype, shape=()):
        arr = np.zeros((n, *shape), dtype=dtype)
        arr[rows] = values
        info[key], info["_" + key] = arr, mask.copy()

    for key, col in _SCALAR_KEYS:
        put(key, rec[:, col], np.float64)
    put("delta_v", st.delta_v, np.float64)
    put("is_success", res.is_success, np.bool_)
    names = np.full(n, None, dtype=object)
    names[rows] = _REASON_TABLE[res.reason]
    info["termination"], info["_termination"] = names, mask.copy()
    put("state", st.x, np.float64, (L.STATE_SIZE,))
    put("target", st.target, np.float64, (7,))
    return info


def take(res: core.Step, rows) -> core.Step:
    """The rows ``rows`` of a Step."""
    st = res.state
    return core.Step(
        core.State(st.x[rows], st.target[rows], st.held[rows], st.delta_v[rows]),
        res.observation[rows], res.reward[rows], res.terms[rows], res.terminated[rows],
        res.reason[rows], res.is_success[rows], res.record[rows], res.action[rows],
    )
