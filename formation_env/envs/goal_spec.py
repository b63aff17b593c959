"""What the goal envs of :mod:`formation_env.envs.goal` share: the goal and reward-input layouts,
:class:`GoalSpec` (the ``Dict`` observation and the vectorised ``compute_reward`` /
``compute_terminated`` / ``compute_truncated``, which rebuild each transition with the achieved
pose and the desired target and evaluate it with the core), the checks of their arguments, and
:data:`TRANSITIONS`, the process's memory of its goal envs' recent steps (for infos without
``reward_inputs``). :mod:`formation_env.envs.goal`'s docstring describes the scheme; it holds
the env classes and re-exports every name here.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces

from formation_env import core, validation
from formation_env.config import EnvConfig, make_config
from formation_env.dynamics import layout as L
from formation_env.envs.spec import AdapterSpec

#: The goal env's task defaults, laid under the caller's ``task`` overrides: a target drawn each
#: episode, position uniform in the 20-200 m shell around the leader, attitude uniform on SO(3).
GOAL_TASK = {"randomize_target": True, "target_distribution": "shell"}
#: Length of a goal: p (3) [m] then q (4) (scalar first, eta >= 0).
GOAL_SIZE = 7
#: The goal-free features of the core's observation that make ``obs["observation"]`` (the
#: goal-dependent ones -- position and attitude errors, the target, the guidance errors --
#: would be wrong for a relabelled goal; a policy rebuilds them from the two goals).
OBSERVATION_FEATURES = ("v", "w_r", "phase", "v_fine", "w_r_fine", "time_to_go")

#: ``info["reward_inputs"]`` (REWARD_INPUTS_SIZE,) float64: what the reward needs beyond the two
#: goals, for one transition.
REWARD_INPUTS = L.Layout("Reward inputs (REWARD_INPUTS_SIZE,), float64:")
RI_STATE = REWARD_INPUTS.add("state", L.STATE_SIZE, "x", "physical state after the step [SI]")
RI_P_BEFORE = REWARD_INPUTS.add("position_before", 3, "p", "p before the step [m] (progress)")
RI_ACTION = REWARD_INPUTS.add("action", 6, "a", "the action as given (the core maps it)")
RI_T = REWARD_INPUTS.add("t", 1, "t", "steps since the reset before the step (-1: a reset)")
RI_NONFINITE = REWARD_INPUTS.add("nonfinite", 1, "0/1", "1: the step left a non-finite state")
REWARD_INPUTS_SIZE = REWARD_INPUTS.size


def goal_config(scenario: str | EnvConfig | dict = "default", **overrides) -> EnvConfig:
    """The goal env's configuration: ``make_config(scenario, **overrides)`` with
    :data:`GOAL_TASK` under the caller's ``task`` overrides (an ``EnvConfig`` is taken as it
    is)."""
    if isinstance(scenario, EnvConfig) and not overrides:
        return scenario
    task = overrides.get("task")
    if task is None or isinstance(task, Mapping):
        overrides = {**overrides, "task": {**GOAL_TASK, **(task or {})}}
    return make_config(scenario, **overrides)


def canonical_quaternions(q: np.ndarray) -> np.ndarray:
    """Rows of q (n, 4) with the scalar part made >= 0 (ties broken on the first non-zero
    component, as the core does): the same attitudes, one sign each (a copy)."""
    q = np.array(q, dtype=np.float64)
    first = q[np.arange(len(q)), np.argmax(q != 0.0, axis=1)]
    q[first < 0.0] *= -1.0
    return q


class GoalSpec:
    """The goal layout, spaces and reward of goal envs of one :class:`AdapterSpec`.

    Attributes:
        adapter_spec: the Formation6DOF adapter spec (physics, time limit, seeding).
        observation_space: ``Dict(observation, achieved_goal, desired_goal)`` of one env.
        goal_space: the Box of a goal (p [m] within the core's sanity bound, q unit).
        columns: the indices of :data:`OBSERVATION_FEATURES` in the core's observation.
    """

    def __init__(self, adapter_spec: AdapterSpec):
        self.adapter_spec = spec = adapter_spec
        p = spec.core_params
        self.columns = np.concatenate([
            np.arange(start, start + b.size) for b, start in core.observation_blocks(p)
            if b.name in OBSERVATION_FEATURES])
        low, high = core.observation_bounds(p)
        bound = np.array([core.MAX_POSITION] * 3 + [1.0] * 4)
        self.goal_space = spaces.Box(-bound, bound, dtype=np.float64)
        self.observation_space = spaces.Dict({
            "observation": spaces.Box(low[self.columns], high[self.columns], dtype=np.float32),
            "achieved_goal": self.goal_space,
            "desired_goal": self.goal_space,
        })

    # --- observations and infos --------------------------------------------------------------
    @staticmethod
    def achieved_goal(x: np.ndarray) -> np.ndarray:
        """(n, 7) the achieved goals [p, q_r (scalar part >= 0)] of physical states x (n, 26)."""
        return np.concatenate([x[:, L.P], canonical_quaternions(x[:, L.Q_R])], axis=1)

    def observation(self, obs: np.ndarray, x: np.ndarray, target: np.ndarray) -> dict:
        """The Dict observation (n rows) of the core's observations obs (n, obs_dim), physical
        states x (n, 26) and targets (n, 7)."""
        achieved = self.achieved_goal(x)
        desired = np.concatenate([target[:, :3], canonical_quaternions(target[:, 3:])], axis=1)
        return {"observation": obs[:, self.columns], "achieved_goal": achieved,
                "desired_goal": desired}

    @staticmethod
    def reward_inputs(x, p_before, action, t0, nonfinite) -> np.ndarray:
        """(n, REWARD_INPUTS_SIZE) rows of :data:`REWARD_INPUTS`."""
        n = x.shape[0]
        ri = np.empty((n, REWARD_INPUTS_SIZE))
        ri[:, RI_STATE], ri[:, RI_P_BEFORE], ri[:, RI_ACTION] = x, p_before, action
        ri[:, RI_T], ri[:, RI_NONFINITE] = t0, nonfinite
        return ri

    @staticmethod
    def reset_inputs(x) -> np.ndarray:
        """Reward inputs of start states x (n, 26): no transition (zero action, t = -1)."""
        n = x.shape[0]
        return GoalSpec.reward_inputs(x, x[:, L.P], np.zeros((n, 6)), -1, 0.0)

    # --- the goal API ------------------------------------------------------------------------
    def _transitions(self, achieved_goal, desired_goal, info):
        """(batch shape, State before, action, State after) of the transitions of ``info``
        with the achieved pose and the desired target (see the module docstring); every input
        is checked first (ValueError naming the argument, the problem and what is allowed)."""
        ag = _goals(achieved_goal, "achieved_goal")
        dg = _goals(desired_goal, "desired_goal")
        ri = _reward_inputs_of(info)
        if ri is None:  # no reward inputs in info (SB3's HER without copy_info_dict)
            ri = TRANSITIONS.lookup(ag)
        _check_reward_inputs(ri)
        try:
            shape = np.broadcast_shapes(ag.shape[:-1], dg.shape[:-1], ri.shape[:-1])
        except ValueError:
            raise ValueError(
                f"achieved_goal {ag.shape}, desired_goal {dg.shape} and info (batch shape "
                f"{ri.shape[:-1]}) do not broadcast to one batch shape") from None
        n = int(np.prod(shape))
        ag = np.broadcast_to(ag, (*shape, GOAL_SIZE)).reshape(n, GOAL_SIZE)
        dg = np.ascontiguousarray(np.broadcast_to(dg, (*shape, GOAL_SIZE)).reshape(n, GOAL_SIZE))
        ri = np.broadcast_to(ri, (*shape, REWARD_INPUTS_SIZE)).reshape(n, REWARD_INPUTS_SIZE)
        x = ri[:, RI_STATE].copy()
        x[:, L.P], x[:, L.Q_R] = ag[:, :3], ag[:, 3:]
        core.check_state(x, self.adapter_spec.core_params, "info['reward_inputs']")
        nonfinite = ri[:, RI_NONFINITE] != 0.0
        x0 = x.copy()
        x0[~nonfinite, L.P] = ri[~nonfinite, RI_P_BEFORE]
        x[nonfinite] = np.nan  # the core restores the state before the step, as it did then
        t0 = ri[:, RI_T].astype(np.int64)
        zeros = np.zeros(n, dtype=np.int64)
        before = core.State(x0, dg, zeros, np.zeros(n), t0)
        after = core.State(x, dg, zeros, np.zeros(n), t0 + 1)
        return shape, before, np.ascontiguousarray(ri[:, RI_ACTION]), after

    def compute_reward(self, achieved_goal, desired_goal, info):
        """The env's step reward for the given goals (float for one transition, else an array
        of the batch shape). ``info``: one info dict, a sequence or object array of them, or a
        batched info (``info["reward_inputs"]`` of shape (..., REWARD_INPUTS_SIZE))."""
        shape, before, action, after = self._transitions(achieved_goal, desired_goal, info)
        reward, _ = core.reward(before, action, after, self.adapter_spec.core_params)
        return float(reward[0]) if shape == () else reward.reshape(shape)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        """Whether the transition ends the episode for the given goals: collision, escape (the
        only goal-dependent cause), tumbling or a non-finite state (bool, or an array)."""
        shape, _, _, after = self._transitions(achieved_goal, desired_goal, info)
        terminated, _ = core.terminal(after, self.adapter_spec.core_params)
        return bool(terminated[0]) if shape == () else terminated.reshape(shape)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        """Whether the transition hits the time limit (goal-independent; bool, or an array)."""
        shape, _, _, after = self._transitions(achieved_goal, desired_goal, info)
        truncated = self.adapter_spec.truncated(after.t)
        return bool(truncated[0]) if shape == () else truncated.reshape(shape)


def _goals(goal, name: str) -> np.ndarray:
    """A goal argument as a float64 (..., GOAL_SIZE) array, or a one-line ValueError naming
    ``name``, the problem and what is allowed: a real numeric array of shape (..., 7), finite,
    the position within the sanity bound and the quaternion unit (:data:`core.QUAT_TOL`)."""
    a = validation.real_array(goal, name, f"(..., {GOAL_SIZE})")
    if a.ndim == 0 or a.shape[-1] != GOAL_SIZE:
        raise ValueError(f"{name} must have shape (..., {GOAL_SIZE}) (p [m], q), got {a.shape}")
    g = np.asarray(a, dtype=np.float64)
    flat = g.reshape(-1, GOAL_SIZE)
    validation.check_pose_rows(
        flat, name, ("position p", "attitude quaternion q"), "...",
        where=f" (of its {flat.shape[0]} goal(s), shape {g.shape})",
        index_note=" (of p [m] 0:3, q 3:7)")
    return g


def _reward_inputs_of(info) -> np.ndarray | None:
    """``info["reward_inputs"]`` of one info, a batched info, or a sequence / array of infos,
    as a (..., REWARD_INPUTS_SIZE) array; None when ``info`` carries none (None, ``{}``, or
    dicts none of which has them: SB3's ``HerReplayBuffer`` with ``copy_info_dict=False``
    passes a list of empty dicts), for :data:`TRANSITIONS` to supply them."""
    need = ("info must be the env's info dict (with 'reward_inputs'), a sequence or array of "
            "them, or a batched info")
    if info is None or (isinstance(info, list | tuple) and len(info) == 0):
        return None
    if isinstance(info, Mapping):
        if "reward_inputs" not in info:
            return None
        ri = validation.real_array(info["reward_inputs"], "info['reward_inputs']",
                              f"(..., {REWARD_INPUTS_SIZE})")
        ri = np.asarray(ri, dtype=np.float64)
    else:
        items = np.asarray(info, dtype=object) if not isinstance(info, np.ndarray) else info
        if items.dtype != object or items.size == 0:
            raise ValueError(f"{need}; got {type(info).__name__} {validation.short(info)}")
        flat = items.reshape(-1)
        if not all(isinstance(d, Mapping) for d in flat):
            raise ValueError(f"{need}; got items that are not dicts")
        has = [("reward_inputs" in d) for d in flat]
        if not any(has):
            return None
        if not all(has):
            raise ValueError(f"{need}; got items without 'reward_inputs' (at "
                             f"{validation.first(np.flatnonzero(~np.array(has)).tolist())}) beside "
                             f"items with them")
        ri = np.stack([np.asarray(validation.real_array(d["reward_inputs"], "info['reward_inputs']",
                                                   f"({REWARD_INPUTS_SIZE},)"), dtype=np.float64)
                       for d in flat])
        ri = ri.reshape(*items.shape, -1)
    if ri.ndim == 0 or ri.shape[-1] != REWARD_INPUTS_SIZE:
        raise ValueError(f"info['reward_inputs'] must have shape (..., {REWARD_INPUTS_SIZE}), "
                         f"got {ri.shape}")
    return ri


def _check_reward_inputs(ri: np.ndarray) -> None:
    """ValueError (one line, naming the column block and what is allowed) unless the reward
    inputs ri (..., REWARD_INPUTS_SIZE) are finite, with an integer step count >= -1, a 0/1
    non-finite flag and a position before the step within the sanity bound (the state is
    checked with the achieved pose in it, by :func:`core.check_state`)."""
    flat = ri.reshape(-1, REWARD_INPUTS_SIZE)
    bad = ~np.isfinite(flat)
    if bad.any():
        rows, cols = np.nonzero(bad)
        blocks = ", ".join(dict.fromkeys(_RI_BLOCK_NAMES[c] for c in cols.tolist()))
        raise ValueError(
            f"info['reward_inputs'] must be finite, got NaN/inf at index "
            f"{validation.first(sorted(set(cols.tolist())))} ({blocks}) in rows "
            f"{validation.first(sorted(set(rows.tolist())))}")
    t, nf = flat[:, RI_T], flat[:, RI_NONFINITE]
    p0 = validation.norms(flat[:, RI_P_BEFORE])
    for ok, part, requirement, values in (
        ((t >= -1) & (t == np.round(t)) & (t <= np.iinfo(np.int64).max // 2),
         f"{RI_T}] (t, steps since the reset before the step)",
         "be an integer >= -1 (-1: a reset)", t),
        ((nf == 0.0) | (nf == 1.0), f"{RI_NONFINITE}] (nonfinite flag)", "be 0 or 1", nf),
        (p0 <= core.MAX_POSITION,
         f"{RI_P_BEFORE.start}:{RI_P_BEFORE.stop}] (position_before, p before the step)",
         f"have norm <= {core.MAX_POSITION:g} m", p0),
    ):
        if not ok.all():
            rows = np.flatnonzero(~ok)
            got = validation.first(f"{v:.6g}" for v in values[rows]).replace("'", "")
            raise ValueError(f"info['reward_inputs'][..., {part} must {requirement}, got {got} "
                             f"in rows {validation.first(rows.tolist())}")


_RI_BLOCK_NAMES = [name for name, sl in (
    ("state", RI_STATE), ("position_before", RI_P_BEFORE), ("action", RI_ACTION),
    ("t", slice(RI_T, RI_T + 1)), ("nonfinite", slice(RI_NONFINITE, RI_NONFINITE + 1)))
    for _ in range(sl.start, sl.stop)]

#: How many transitions :data:`TRANSITIONS` remembers by default: SB3's default replay buffer
#: size (``buffer_size = 1_000_000``), about 0.45 GB when full.
TRANSITION_MEMORY_SIZE = 1_000_000


class TransitionMemory:
    """The reward inputs of the last ``capacity`` steps of this process's goal envs, keyed by
    the achieved goal each step reached (its exact float64 bits).

    ``compute_reward`` (and ``compute_terminated`` / ``compute_truncated``) look them up when
    the ``info`` they are given carries no ``reward_inputs``: SB3's ``HerReplayBuffer`` with its
    default ``copy_info_dict=False`` keeps no infos and passes empty dicts, with the stored
    next ``achieved_goal`` (float64, the bits the env returned). Every single and vector goal
    env of the process records into the one module-level instance :data:`TRANSITIONS`, so the
    envs of a ``DummyVecEnv`` share it (HER calls the first env's ``compute_reward`` for all).
    A pose reached twice (a step that left a non-finite state keeps the pose before it) holds
    the later step's inputs. Rows are allocated as they fill (about 450 bytes a transition).
    Recording adds about 15 % to a step of the 32-env vector env (measured on a loaded 2-core
    machine: 1.39 -> 1.62 ms), about 1 % of the SAC recipe's wall time (its gradient steps
    dominate); ``TRANSITIONS.resize(0)`` turns it off where every ``compute_reward`` gets the
    infos (``FormationHerReplayBuffer``, ``copy_info_dict=True``).
    """

    _CHUNK = 1 << 16

    def __init__(self, capacity: int = TRANSITION_MEMORY_SIZE):
        self.resize(capacity)

    def resize(self, capacity: int) -> None:
        """Forget everything and remember up to ``capacity`` transitions (0: record none; then
        ``compute_reward`` needs infos with ``reward_inputs``)."""
        if not validation.is_int(capacity) or capacity < 0:
            raise ValueError(f"capacity must be an int >= 0 (0: record nothing), got "
                             f"{validation.short(capacity)}")
        self.capacity = int(capacity)
        self._index: dict[bytes, int] = {}
        self._keys: list[bytes | None] = []
        self._chunks: list[np.ndarray] = []
        self._next = 0

    def __len__(self) -> int:
        return len(self._index)

    def record(self, goals: np.ndarray, inputs: np.ndarray) -> None:
        """Remember rows ``inputs`` (n, REWARD_INPUTS_SIZE) under the achieved goals (n, 7)."""
        cap = self.capacity
        n = len(goals)
        if cap == 0 or n == 0:
            return
        if n > cap:  # only the last cap rows can stay
            goals, inputs, n = goals[n - cap:], inputs[n - cap:], cap
        buf = np.ascontiguousarray(goals, dtype=np.float64).tobytes()
        width = 8 * GOAL_SIZE
        start = self._next
        slots = (start + np.arange(n)) % cap
        top = int(slots.max()) + 1
        if top > len(self._keys):
            self._keys.extend([None] * (top - len(self._keys)))
        while len(self._chunks) * self._CHUNK < top:
            c = len(self._chunks)
            self._chunks.append(np.empty((min(self._CHUNK, cap - c * self._CHUNK),
                                          REWARD_INPUTS_SIZE)))
        index, keys = self._index, self._keys
        for i, slot in enumerate(slots.tolist()):
            old = keys[slot]
            if old is not None and index.get(old) == slot:
                del index[old]
            key = buf[i * width:(i + 1) * width]
            keys[slot] = key
            index[key] = slot
        self._scatter(slots, np.asarray(inputs, dtype=np.float64), start + n <= cap)
        self._next = (start + n) % cap

    def _scatter(self, slots, rows, increasing):
        """Write rows into the slots (``increasing``: they do not wrap round the ring)."""
        chunk, row = np.divmod(slots, self._CHUNK)
        if increasing and chunk[0] == chunk[-1]:
            self._chunks[int(chunk[0])][row] = rows
            return
        for c in np.unique(chunk):
            sel = chunk == c
            self._chunks[int(c)][row[sel]] = rows[sel]

    def lookup(self, goals: np.ndarray) -> np.ndarray:
        """The remembered reward inputs (..., REWARD_INPUTS_SIZE) of achieved goals (..., 7),
        or ValueError naming the rows no recorded step reached."""
        flat = np.ascontiguousarray(goals, dtype=np.float64).reshape(-1, GOAL_SIZE)
        buf, width, get = flat.tobytes(), 8 * GOAL_SIZE, self._index.get
        slots = np.array([get(buf[i:i + width], -1) for i in range(0, len(buf), width)],
                         dtype=np.int64)
        missing = np.flatnonzero(slots < 0).tolist()
        if missing:
            raise ValueError(
                "info carries no 'reward_inputs' (SB3's HerReplayBuffer with copy_info_dict="
                "False passes empty dicts), and achieved_goal rows "
                f"{validation.first(missing)} (of {len(flat)}) are not poses reached by a step of "
                f"this process's goal envs in their last {self.capacity} steps "
                "(formation_env.envs.goal.TRANSITIONS): pass the step's info, or use "
                "copy_info_dict=True or agents.goal.FormationHerReplayBuffer (needed with a "
                "SubprocVecEnv of several envs, a loaded replay buffer or one larger than the "
                "memory)")
        out = np.empty((len(flat), REWARD_INPUTS_SIZE))
        if len(flat):
            chunk, row = np.divmod(slots, self._CHUNK)
            for c in np.unique(chunk):
                sel = chunk == c
                out[sel] = self._chunks[int(c)][row[sel]]
        return out.reshape(*np.shape(goals)[:-1], REWARD_INPUTS_SIZE)


#: The process's :class:`TransitionMemory` (``TRANSITIONS.resize(n)`` to change its size).
TRANSITIONS = TransitionMemory()
