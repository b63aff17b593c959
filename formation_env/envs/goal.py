"""FormationGoal6DOF-v0: the goal-conditioned env (Gymnasium-Robotics convention) over the same
core as Formation6DOF-v0, for hindsight experience replay (HER).

:class:`GoalSpec` holds what the single env (:class:`FormationGoal6DOFEnv`) and the vector env
(:class:`FormationGoal6DOFVectorEnv`) share: the ``Dict`` observation, the goal layout, the
reward inputs that go into ``info`` and the vectorised ``compute_reward`` /
``compute_terminated`` / ``compute_truncated``. Both adapters are the Formation6DOF-v0 adapters
with the configuration's randomised target (``task.target_distribution = "shell"`` by default)
and their output re-arranged: the physics, the target draws, the reward, the termination and
the success test are the core's (:mod:`formation_env.core`), never recomputed here.

The goal is the relative pose: ``g = [p (3) m, LVLH; q (4) follower body relative to leader
body, scalar first, eta >= 0]``. ``compute_reward(achieved_goal, desired_goal, info)`` rebuilds
the transition from ``info["reward_inputs"]`` (:data:`REWARD_INPUTS`: the state after the step,
the position before it, the action and the step count) with the achieved pose in place of the
state's and the desired pose as the target, and evaluates it with :func:`core.reward`: the
core's step reward for that goal, bit for bit. An ``info`` without them (SB3's
``HerReplayBuffer`` with its default ``copy_info_dict=False`` passes empty dicts) has them
looked up by the achieved goal in :data:`TRANSITIONS`, the process's memory of its goal envs'
recent steps. Every goal and reward input is checked first (one-line ValueErrors).
"""

from __future__ import annotations

from collections.abc import Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from formation_env import core, validation
from formation_env.config import EnvConfig, make_config
from formation_env.dynamics import layout as L
from formation_env.envs.formation import Formation6DOFEnv
from formation_env.envs.spec import TASK_LIMIT, AdapterSpec
from formation_env.envs.vector import Formation6DOFVectorEnv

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
    bad = ~np.isfinite(flat)
    if bad.any():
        rows, cols = np.nonzero(bad)
        raise ValueError(
            f"{name} must be finite, got NaN/inf at index "
            f"{validation.first(sorted(set(cols.tolist())))}"
            f" (of p [m] 0:3, q 3:7) in rows {validation.first(sorted(set(rows.tolist())))} "
            f"(of its {flat.shape[0]} goal(s), shape {g.shape})")
    pos, quat = validation.norms(flat[:, :3]), validation.norms(flat[:, 3:])
    for ok, part, requirement, values in (
        (pos <= core.MAX_POSITION, "0:3] (position p)", f"have norm <= {core.MAX_POSITION:g} m",
         pos),
        (np.abs(quat - 1.0) <= core.QUAT_TOL, "3:7] (attitude quaternion q)",
         f"be a unit quaternion, scalar first (| |q| - 1 | <= {core.QUAT_TOL:g})", quat),
    ):
        if not ok.all():
            rows = np.flatnonzero(~ok)
            got = validation.first(f"{v:.6g}" for v in values[rows]).replace("'", "")
            raise ValueError(f"{name}[..., {part} must {requirement}, got norm {got} in rows "
                             f"{validation.first(rows.tolist())} (of its {flat.shape[0]} goal(s), "
                             f"shape {g.shape})")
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


class GoalMethods(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A wrapper that gives the env beneath it ``compute_reward`` / ``compute_terminated`` /
    ``compute_truncated`` (the wrapped env's, found with ``env.get_wrapper_attr``): Gymnasium
    1.x wrappers forward no attributes. ``gym.make("FormationGoal6DOF-v0")`` needs none (it
    returns the env itself); wrap an env that has wrappers around it, e.g.
    ``GoalMethods(gym.make("FormationGoal6DOF-v0", max_episode_steps=100))``, for code that
    calls ``env.compute_reward`` (SB3's ``check_env``). Steps and resets pass through."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_reward")(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_terminated")(achieved_goal, desired_goal,
                                                               info)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_truncated")(achieved_goal, desired_goal, info)


class _GoalMethods:
    """The goal-env methods of Gymnasium-Robotics' convention, for any batch of goals and the
    infos of :class:`GoalSpec` (shared by the single and the vector goal env)."""

    goal_spec: GoalSpec

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.goal_spec.compute_reward(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self.goal_spec.compute_terminated(achieved_goal, desired_goal, info)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self.goal_spec.compute_truncated(achieved_goal, desired_goal, info)


class FormationGoal6DOFEnv(_GoalMethods, Formation6DOFEnv):
    r"""Spacecraft formation flying, full 6-DOF, goal-conditioned: fly the follower to a pose
    drawn each episode (Gymnasium-Robotics' goal-env convention, for HER).

    ## Description
    The physics, actuators, start, reward, termination and success test of
    ``Formation6DOF-v0`` (its docstring is the full spec), with two differences: the desired
    pose is drawn each episode (by default a position uniform in the volume of the 20-200 m
    shell around the leader, outside the 2 m keep-out radius, and an attitude uniform on
    SO(3)), and the observation is a ``Dict`` that separates the goal from the rest, so that
    hindsight experience replay can relabel the goal of stored transitions and recompute their
    reward with :meth:`compute_reward`.

    ## Action Space
    As ``Formation6DOF-v0``: ``Box(-1, 1, (6,), float32)``, force (LVLH) and torque (body) in
    units of the actuator limits, the same map and the same errors for bad actions.

    ## Observation Space
    ``Dict`` with three keys:

    | Key               | Space               | Content                                  |
    |-------------------|---------------------|------------------------------------------|
    | ``observation``   | ``Box (14,) float32``| v / 0.3 m/s, w_r / 0.1 rad/s (clipped to |
    |                   |                     | +-10), cos nu, sin nu, tanh(v / 0.03 m/s),|
    |                   |                     | tanh(w_r / 0.003 rad/s); +2 with         |
    |                   |                     | ``observation.time_to_go``               |
    | ``achieved_goal`` | ``Box (7,) float64``| the pose: p [m] (LVLH), q_r (eta >= 0)   |
    | ``desired_goal``  | ``Box (7,) float64``| the target: p_d [m], q_d (eta >= 0)      |

    ``observation`` holds only the goal-free features of ``Formation6DOF-v0``'s observation
    (the columns of the same compiled pass): a position or attitude error in it would be wrong
    for a relabelled goal. A policy builds the errors from the two goals (the training recipe's
    ``agents.goal.GoalFeaturesExtractor`` computes exactly the default env's error features, in
    the network). ``observation.guidance_features`` has no effect here (they depend on the goal).

    ## Rewards
    ``Formation6DOF-v0``'s reward for the episode's goal, every term in ``info["reward_*"]``.
    ``compute_reward(achieved_goal, desired_goal, info)`` is that reward for any goals: it
    rebuilds the transition from ``info["reward_inputs"]`` (37,) -- the state after the step,
    the position before it (the optional progress term), the action (the effort and fuel terms),
    the step count (the optional arrival time) and whether the step went non-finite -- puts the
    achieved pose into the state and the desired pose into the target, and evaluates it with
    the core's reward (:func:`formation_env.core.reward`). The velocity and rate guidance terms
    read v and w_r from that state and the guidance field from the desired goal, so a relabelled
    reward is exactly the reward the env pays for that goal: equal, bit for bit, for any batch
    shape. ``info`` may be one info (broadcast over the goals), a sequence or array of infos
    (SB3's ``HerReplayBuffer`` passes an array of dicts) or a batched info (the vector env's).

    Stock SB3 HER works as its docs show it, ``SAC("MultiInputPolicy",
    gym.make("FormationGoal6DOF-v0"), replay_buffer_class=HerReplayBuffer)``: with the default
    ``copy_info_dict=False`` SB3 keeps no infos and calls ``compute_reward(next achieved goals,
    goals, [{}, ...])``. An ``info`` without ``reward_inputs`` (None, ``{}`` or empty dicts) has
    them looked up by the achieved goal (its exact float64 bits, as the env returned it) in
    :data:`TRANSITIONS`: every goal env of the process (single or vector; the envs of a
    ``DummyVecEnv`` or of the project's batched SB3 vec env) records the reward inputs of its
    last 1,000,000 steps (``TRANSITIONS.resize(n)``; about 450 bytes a step), so the reward is
    the same, bit for bit. That needs the steps to have run in the process of the env whose
    ``compute_reward`` is called (HER calls env 0's): with a ``SubprocVecEnv`` of several envs,
    a replay buffer loaded from disk or one larger than the memory, use
    ``replay_buffer_kwargs={"copy_info_dict": True}`` or ``agents.goal.FormationHerReplayBuffer``
    (the recipe's: 37 floats a transition), else ``compute_reward`` raises a ValueError saying
    so. ``gym.make`` returns the env itself (no ``PassiveEnvChecker`` / ``OrderEnforcing``:
    Gymnasium 1.x wrappers forward no attributes), so ``env.compute_reward`` and SB3's
    ``check_env(gym.make("FormationGoal6DOF-v0"))`` work; an env with wrappers around it can be
    wrapped in :class:`GoalMethods`, or use ``env.unwrapped.compute_reward`` /
    ``env.get_wrapper_attr("compute_reward")`` (what SB3's ``env_method`` does).

    The goal methods check their inputs first and raise a one-line ValueError naming the
    argument: a goal must be a real array of shape (..., 7), finite, with the position of norm
    <= 1e12 m and a unit quaternion (| |q| - 1 | <= 1e-6); ``info["reward_inputs"]`` of shape
    (..., 37), finite, with a valid state (:func:`formation_env.core.check_state`, with the
    achieved pose in it), an integer step count >= -1 and a 0/1 non-finite flag.

    The reward is Markov in (state after the step, goal, action): it does not read the hold
    counter. The success test does (see Episode End), so it stays a metric and is never a
    reward input: relabelling never needs the counter, and no term pays for reaching.

    ## Starting State
    As ``Formation6DOF-v0`` (10 m behind the leader, co-moving, with noise; true anomaly
    uniform). The target (``task.randomize_target``, on here) is drawn after the start from
    ``task.target_distribution``: ``"shell"`` (default here): position uniform in the volume
    of the shell of radii ``task.target_radius_range`` = (20, 200) m around the leader,
    attitude uniform on SO(3); ``"box"``: ``Formation6DOF-v0``'s randomised target.

    ## Episode End
    As ``Formation6DOF-v0``: terminated on collision (2 m), escape (1 km from the target),
    tumbling (1 rad/s) or a non-finite state; truncated at ``task.max_episode_steps`` (2000).
    ``compute_terminated`` / ``compute_truncated`` give both for any goals (escape is the only
    goal-dependent cause). ``info["is_success"]``: the default task's test -- within 1 m,
    1 cm/s, 1 deg and 0.1 deg/s of the desired goal, held over the last 300 s
    (``task.success_hold_time``); read it at the episode's end. It is not a termination: the
    episode runs on (the hold is part of the task). SB3's ``HerReplayBuffer`` keeps the
    recorded ``dones``: a relabelled goal more than 1 km from the achieved pose (the escape
    radius) would end the episode under that goal but is stored as not ended.

    ## Arguments
    ``gym.make("FormationGoal6DOF-v0", scenario="default", render_mode=None, **overrides)``:
    the arguments of ``Formation6DOF-v0``; ``task`` overrides are laid over
    ``{"randomize_target": True, "target_distribution": "shell"}``, e.g.
    ``task={"target_radius_range": [50, 100]}``. ``reset(seed, options)`` as there
    (``options={"state": x0}``). ``env.unwrapped.plant`` has the episode's goal as its target
    (what a model-based controller flies to).

    ## Version History
    * v0: initial version (the core of Formation6DOF-v0 with the reward "v4"; shell target
      distribution; ``reward_inputs`` in ``info``).
    * v0, later revision (same ID; observations, rewards and episodes unchanged bit for bit):
      ``gym.make`` returns the env without Gymnasium's ``PassiveEnvChecker`` and
      ``OrderEnforcing`` wrappers (``env.compute_reward`` works on it; the env checks the
      reset-before-step order itself); ``compute_reward`` / ``compute_terminated`` /
      ``compute_truncated`` take infos without ``reward_inputs`` (SB3's stock
      ``HerReplayBuffer``) through :data:`TRANSITIONS`, and refuse malformed goals and reward
      inputs with a one-line ValueError (a zero or huge goal and zero reward inputs raised
      ZeroDivisionError; NaN goals gave NaN rewards and ``compute_terminated`` True).
    """

    def __init__(self, scenario: str | EnvConfig | dict = "default",
                 render_mode: str | None = None, **overrides):
        super().__init__(goal_config(scenario, **overrides), render_mode)
        self.goal_spec = GoalSpec(self.adapter_spec)
        self.observation_space = self.goal_spec.observation_space

    def _goal_obs(self, obs):
        st = self._state
        out = self.goal_spec.observation(obs[None, :], st.x, st.target)
        return {k: v[0] for k, v in out.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        info["reward_inputs"] = GoalSpec.reset_inputs(self._state.x)[0]
        return self._goal_obs(obs), info

    def step(self, action):
        st = self._state
        if st is not None:
            p_before, t0 = st.x[0, L.P].copy(), self._steps
        obs, reward, terminated, truncated, info = super().step(action)
        a = np.asarray(action, dtype=np.float64).reshape(1, 6)
        info["reward_inputs"] = GoalSpec.reward_inputs(
            self._state.x, p_before, a, t0, "nonfinite" in info["termination"])[0]
        goal_obs = self._goal_obs(obs)
        TRANSITIONS.record(goal_obs["achieved_goal"][None, :], info["reward_inputs"][None, :])
        return goal_obs, reward, terminated, truncated, info

class FormationGoal6DOFVectorEnv(_GoalMethods, Formation6DOFVectorEnv):
    """``num_envs`` copies of :class:`FormationGoal6DOFEnv` (whose docstring is the spec)
    stepped together over the batched core: the registered ``vector_entry_point``
    (``gym.make_vec("FormationGoal6DOF-v0", n, vectorization_mode="vector_entry_point")``).

    Env i reset with ``seed`` gets ``seed + i`` and produces what the single env reset with
    ``seed + i`` produces; the arguments, auto-reset modes and errors are those of
    :class:`~formation_env.envs.vector.Formation6DOFVectorEnv`. Infos are batched
    (``info["reward_inputs"]`` (num_envs, 37)); ``compute_reward`` and the other goal methods
    take them as they are, or any of the forms the single env takes.
    """

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | str | None = TASK_LIMIT,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        scenario: str | EnvConfig | dict = "default",
        **overrides,
    ):
        super().__init__(num_envs, max_episode_steps, render_mode, autoreset_mode,
                         scenario=goal_config(scenario, **overrides))
        self.goal_spec = GoalSpec(self.adapter_spec)
        self.single_observation_space = self.goal_spec.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def _goal_obs(self, obs):
        st = self._batch.state
        return self.goal_spec.observation(obs, st.x, st.target)

    @staticmethod
    def _add_inputs(info, transition, p_before, action, t0):
        """Put ``reward_inputs`` into the batched ``info`` (rows ``transition`` a step, the
        others a reset)."""
        x = info["state"]
        nonfinite = np.array(["nonfinite" in (s or "") for s in info["termination"]])
        tr = transition[:, None]
        ri = GoalSpec.reward_inputs(
            x, np.where(tr, p_before, x[:, L.P]), np.where(tr, action, 0.0),
            np.where(transition, t0, -1), nonfinite & transition)
        info["reward_inputs"], info["_reward_inputs"] = ri, info["_state"].copy()

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self._add_inputs(info, np.zeros(self.num_envs, dtype=np.bool_), 0.0, 0.0, 0)
        return self._goal_obs(obs), info

    def step(self, actions):
        b = self._batch
        n = self.num_envs
        if b.state is not None:
            p_before, t0 = b.state.x[:, L.P].copy(), b.steps.copy()
            skip = self._prev_done.copy()
        obs, reward, terminated, truncated, info = super().step(actions)
        a = core.check_action(actions, n)
        mode = self.autoreset_mode
        goal_obs = self._goal_obs(obs)
        if mode == AutoresetMode.NEXT_STEP:
            stepped = ~skip
            self._add_inputs(info, stepped, p_before, a, t0)
        elif mode == AutoresetMode.SAME_STEP:
            done = info.get("_final_info", np.zeros(n, dtype=np.bool_))
            stepped = ~done
            self._add_inputs(info, ~done, p_before, a, t0)
            if done.any():
                self._add_inputs(info["final_info"], done, p_before, a, t0)
                final_obs = info["final_obs"]
                fin = info["final_info"]
                for i in np.flatnonzero(done):
                    one = self.goal_spec.observation(final_obs[i][None, :], fin["state"][i:i + 1],
                                                     fin["target"][i:i + 1])
                    final_obs[i] = {k: v[0] for k, v in one.items()}
                    TRANSITIONS.record(one["achieved_goal"], fin["reward_inputs"][i:i + 1])
        else:
            stepped = np.ones(n, dtype=np.bool_)
            self._add_inputs(info, stepped, p_before, a, t0)
        TRANSITIONS.record(goal_obs["achieved_goal"][stepped], info["reward_inputs"][stepped])
        return goal_obs, reward, terminated, truncated, info
