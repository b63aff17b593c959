"""What every adapter of Formation6DOF-v0 is built from, and the public model interface.

:class:`AdapterSpec` is computed once from an :class:`~formation_env.config.EnvConfig`. The
single env (:mod:`formation_env.envs.formation`), the Gymnasium vector env
(:mod:`formation_env.envs.vector`) and the SB3 VecEnv (:mod:`formation_env.envs.sb3`) each hold
one and take from it, and from nowhere else:

* the observation and action spaces (one env's);
* the time limit :attr:`AdapterSpec.max_episode_steps`: ``task.max_episode_steps`` unless a
  vector adapter's ``max_episode_steps`` argument overrides it (``None``: no limit). Every
  adapter truncates its episodes itself at that step count;
* the info layout: :data:`INFO_KEYS`, one dict per env (:meth:`AdapterSpec.infos`, the single
  env's and SB3's) or Gymnasium's batched layout (:meth:`AdapterSpec.batched_info`);
* the seeding rule: env i of n reset with ``seed`` is seeded with ``seed + i``
  (:meth:`AdapterSpec.seed_list`), its generator is gymnasium's ``seeding.np_random`` of that
  seed (what ``gymnasium.Env.reset(seed=...)`` makes; :func:`generator`), and its start state is
  drawn from that generator alone (:meth:`AdapterSpec.start`);
* :meth:`AdapterSpec.plant`: the :class:`Plant` of a batch of core states -- what every adapter
  exposes as ``plant`` (``env.unwrapped.plant``) for model-based controllers, the evaluation,
  MPC and the fuel floor.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from formation_env import core, validation
from formation_env.config import EnvConfig
from formation_env.dynamics import layout as L

#: ``max_episode_steps`` of :class:`AdapterSpec` (and of the vector adapters) by default: the
#: configuration's ``task.max_episode_steps``.
TASK_LIMIT = "task"

#: The info keys taken from the columns of :attr:`core.Step.record`, and those columns.
RECORD_INFO = (
    *(("reward_" + name, core.R_TERMS0 + j) for j, name in enumerate(core.TERM_NAMES)),
    ("position_error", core.R_POS_ERR),
    ("velocity_error", core.R_VEL_ERR),
    ("attitude_error", core.R_ATT_ERR),
    ("rate_error", core.R_RATE_ERR),
    ("distance_to_leader", core.R_DIST_LEADER),
)
_RECORD_KEYS = tuple(key for key, _ in RECORD_INFO)
_RECORD_COLS = np.array([col for _, col in RECORD_INFO])
if np.array_equal(_RECORD_COLS, np.arange(_RECORD_COLS[0], _RECORD_COLS[0] + len(_RECORD_COLS))):
    _RECORD_COLS = slice(int(_RECORD_COLS[0]), int(_RECORD_COLS[0]) + len(_RECORD_COLS))  # a view
#: The info values of one record row given as a list.
_pick_record = operator.itemgetter(
    _RECORD_COLS if isinstance(_RECORD_COLS, slice) else tuple(_RECORD_COLS.tolist()))


def _record_values(row: np.ndarray) -> list:
    """The record info values (Python floats) of one record row, in key order."""
    if isinstance(_RECORD_COLS, slice):
        return row[_RECORD_COLS].tolist()
    return list(_pick_record(row.tolist()))


#: Every info key, in order: the reward terms (``reward_*``), ``position_error`` [m],
#: ``velocity_error`` [m/s], ``attitude_error`` [deg], ``rate_error`` [deg/s],
#: ``distance_to_leader`` [m], ``delta_v`` [m/s], ``is_success``, ``termination`` (the cause's
#: name, ``""`` while running), ``state`` (26,) and ``target`` (7,).
INFO_KEYS = (*_RECORD_KEYS, "delta_v", "is_success", "termination", "state", "target")
#: The keys of a batched info, each followed by its mask, as ``SyncVectorEnv`` orders them.
_BATCHED_KEYS = tuple(k for key in INFO_KEYS for k in (key, "_" + key))
#: The reward-term keys of an info (zeroed by the single env after the end of an episode).
TERM_KEYS = _RECORD_KEYS[: core.N_TERMS]
_REASON_NAMES = np.array([core.reason_names(c) for c in range(2 ** len(core.REASONS))],
                         dtype=object)
_REASON_NAME = tuple(_REASON_NAMES.tolist())  # indexed by a Python int


def generator(seed: int | None) -> tuple[np.random.Generator, int]:
    """``(generator, seed)`` of an env seeded with ``seed`` (None: fresh entropy, whose seed is
    returned), as ``gymnasium.Env.reset(seed=seed)`` makes them."""
    return seeding.np_random(seed)


@dataclass(frozen=True, eq=False)
class Plant:
    """The controlled envs' physical model and state, batch-first (n envs): the public model
    interface of every adapter (``env.unwrapped.plant``; a snapshot: the state and targets are
    copies, ``packed_model`` a read-only view).

    What it promises is what a flight controller may know: the state it has measured and the
    nominal model. Without navigation errors (the default) ``state`` is the true state; with
    ``scenario.navigation`` it is the measured state behind the current observation (bias,
    noise and delay included; :mod:`formation_env.realism`). ``packed_model`` and
    ``model_params`` are always the nominal model: with ``scenario.dispersion`` the true
    per-episode parameters differ and are not exposed here. The true state is in every step's
    ``info["state"]``.

    Attributes:
        config: the envs' configuration.
        state: (n, 26) physical states [SI] (:mod:`formation_env.dynamics.layout`): the true
            ones, or the measured ones under ``scenario.navigation``.
        target_p: (n, 3) desired relative position p_d [m], LVLH.
        target_q: (n, 4) desired relative attitude q_d, follower body relative to leader body.
        packed_model: (n, PARAM_SIZE) the nominal packed physics parameters
            (``model_params.pack()``), what :mod:`formation_env.dynamics` (kernel and model)
            takes.
        model_params: the :class:`~formation_env.dynamics.params.ModelParams` behind them.
        action_scale: (6,) the actuator limits [N, N, N, N m, N m, N m] (action 1 maps to them).
        action_exponent: k of the action map ``u = action_scale * sign(a) |a|^k``.
        dt: control step [s].
        max_episode_steps: the time limit [steps] (None: no limit).
    """

    config: EnvConfig
    state: np.ndarray
    target_p: np.ndarray
    target_q: np.ndarray
    packed_model: np.ndarray
    model_params: Any
    action_scale: np.ndarray
    action_exponent: float
    dt: float
    max_episode_steps: int | None

    @property
    def num_envs(self) -> int:
        return self.state.shape[0]

    def action_of(self, u) -> np.ndarray:
        """The action (..., 6) that applies the input u (..., 6) [N, N m] in the actuator axes,
        saturated at the limits (:func:`formation_env.core.action_of_input`)."""
        return core.action_of_input(u, self.action_scale, self.action_exponent)

    def input_of(self, action) -> np.ndarray:
        """The input [N, N m] an action (..., 6) applies (:func:`formation_env.core.
        input_of_action`, the env's action map)."""
        return core.input_of_action(action, self.action_scale, self.action_exponent)

    @classmethod
    def stack(cls, plants) -> Plant:
        """One Plant of the envs of ``plants`` (all of one configuration and time limit), e.g.
        those of the single envs of an SB3 ``DummyVecEnv``; ValueError if they differ."""
        plants = list(plants)
        first = plants[0]
        for p in plants[1:]:
            if p.config != first.config or p.max_episode_steps != first.max_episode_steps:
                raise ValueError("Plant.stack: the envs differ in configuration or time limit")
        if len(plants) == 1:
            return first
        return cls(
            first.config,
            *(np.concatenate([getattr(p, name) for p in plants])
              for name in ("state", "target_p", "target_q", "packed_model")),
            first.model_params, first.action_scale, first.action_exponent, first.dt,
            first.max_episode_steps,
        )


class AdapterSpec:
    """Spaces, time limit, info layout, seeding rule and plant of Formation6DOF-v0 envs of one
    configuration (see the module docstring), derived once.

    Args:
        config: the validated configuration.
        max_episode_steps: the time limit [steps]: an int >= 1, ``None`` (no limit) or
            :data:`TASK_LIMIT` (default: ``config.task.max_episode_steps``).

    Attributes:
        config, max_episode_steps: as given (the limit resolved).
        core_params: the core's :class:`~formation_env.core.Params` of ``config``.
        model_params: the physics parameters (:class:`~formation_env.dynamics.params.ModelParams`).
        observation_space, action_space: one env's spaces.
        action_scale (6,), action_exponent, dt: the action map and the control step [s].
    """

    def __init__(self, config: EnvConfig, max_episode_steps: int | str | None = TASK_LIMIT):
        if isinstance(max_episode_steps, str):
            if max_episode_steps != TASK_LIMIT:
                raise TypeError(f"max_episode_steps must be an int >= 1, None or {TASK_LIMIT!r} "
                                f"(the task's), got str {validation.short(max_episode_steps)}")
            max_episode_steps = config.task.max_episode_steps
        self.max_episode_steps = core.check_count(max_episode_steps, "max_episode_steps",
                                                  optional=True)
        self.config = config
        self.core_params = p = core.make_params(config)
        self.model_params = config.scenario.model_params()
        low, high = core.observation_bounds(p)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
        self.action_scale = p.action_scale.copy()
        self.action_exponent = p.action_exponent
        self.dt = p.dt

    # --- time limit --------------------------------------------------------------------------
    def truncated(self, steps: np.ndarray) -> np.ndarray:
        """(n,) bool: which envs, ``steps`` (n,) into their episodes, hit the time limit."""
        if self.max_episode_steps is None:
            return np.zeros(steps.shape, dtype=np.bool_)
        return steps >= self.max_episode_steps

    # --- seeding -----------------------------------------------------------------------------
    def seed_list(self, seed, n: int) -> list[int | None]:
        """The validated per-env seeds of ``seed`` for n envs: ``None`` (n Nones), an int >= 0
        (env i gets seed + i) or a sequence of n ints >= 0 / Nones; else TypeError /
        ValueError."""
        allowed = f"an int >= 0, a list of num_envs = {n} ints (or Nones), or None"
        if seed is None:
            return [None] * n
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool | np.bool_):
            if seed < 0:
                raise ValueError(f"seed must be {allowed}, got {seed}")
            return [int(seed) + i for i in range(n)]
        if isinstance(seed, str | bytes | Mapping) or not isinstance(seed, Iterable):
            raise TypeError(
                f"seed must be {allowed}, got {type(seed).__name__} {validation.short(seed)}"
            )
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"a list of seeds must have num_envs = {n} entries, got {len(seeds)}")
        return [core.check_seed(s, f"seed[{i}]") for i, s in enumerate(seeds)]

    def start(self, seed: int) -> core.State:
        """The start state (one row) of the episode of an env reset with ``seed``."""
        return core.initial(generator(core.check_seed(seed))[0], self.core_params, 1)

    # --- info layout -------------------------------------------------------------------------
    def infos(self, res: core.Step, extra: tuple[str, list] | None = None
              ) -> list[dict[str, Any]]:
        """One info dict (:data:`INFO_KEYS`) per env (row) of ``res``, with Python scalars; the
        ``state`` and ``target`` arrays are rows of fresh copies. ``extra``: ``(key, values)``,
        one more key (last), ``values[i]`` env i's."""
        st = res.state
        dv, ok, why = st.delta_v, res.is_success, res.reason
        if len(dv) == 1:
            info = self.info_of_row(res)
            if extra is not None:
                info[extra[0]] = extra[1][0]
            return [info]
        tail = (dv.tolist(), ok.tolist(), _REASON_NAMES[why].tolist(), st.x.copy(),
                st.target.copy())
        keys = INFO_KEYS if extra is None else (*INFO_KEYS, extra[0])
        tails = zip(*tail) if extra is None else zip(*tail, extra[1])
        return [dict(zip(keys, (*values, *more)))
                for values, more in zip(res.record[:, _RECORD_COLS].tolist(), tails)]

    def info_of_row(self, res: core.Step) -> dict[str, Any]:
        """:meth:`infos` of a Step of one row (the single env's hot path): its one dict."""
        st = res.state
        values = _record_values(res.record[0])
        values += (st.delta_v.item(), res.is_success.item(), _REASON_NAME[res.reason.item()],
                   st.x[0].copy(), st.target[0].copy())
        return dict(zip(INFO_KEYS, values))

    def batched_info(self, n: int, rows, res: core.Step) -> dict[str, Any]:
        """The infos of ``res`` (a Step whose rows are envs ``rows`` of n, or all n envs when
        ``rows`` is None) in ``SyncVectorEnv``'s layout: each key of :data:`INFO_KEYS` an
        (n, ...) array with a ``_key`` bool mask, in the order key, ``_key``, next key, ...
        Every array is fresh (copied out of ``res``, whose arrays may be reused buffers); the
        record keys of one call are rows of one (len(record keys), n) array, the masks rows of
        another."""
        st = res.state
        if rows is None:  # every step's: as few Python operations as the layout allows
            values = [None] * len(_BATCHED_KEYS)
            values[0::2] = (*res.record[:, _RECORD_COLS].T.copy(), st.delta_v.copy(),
                            res.is_success.copy(), _REASON_NAMES[res.reason], st.x.copy(),
                            st.target.copy())
            values[1::2] = np.ones((len(INFO_KEYS), n), dtype=np.bool_)
            return dict(zip(_BATCHED_KEYS, values))
        tail = (st.delta_v, res.is_success, _REASON_NAMES[res.reason], st.x, st.target)
        info = {}
        mask = np.zeros(n, dtype=np.bool_)
        mask[rows] = True
        for key, v in zip(INFO_KEYS, (*res.record[:, _RECORD_COLS].T, *tail)):
            shape = (n, *v.shape[1:])
            arr = np.full(shape, None) if v.dtype == object else np.zeros(shape, v.dtype)
            arr[rows] = v
            info[key], info["_" + key] = arr, mask.copy()
        return info

    def batched_info_of(self, copies, reason: np.ndarray) -> dict[str, Any]:
        """:meth:`batched_info` of every env from the fresh arrays of a
        :class:`~formation_env.envs.batch.Copies` (the same keys and values, no copy made
        here) and the (n,) termination codes ``reason``."""
        values = [None] * len(_BATCHED_KEYS)
        values[0::2] = (*copies.record, copies.delta_v, copies.is_success,
                        _REASON_NAMES[reason], copies.x, copies.target)
        values[1::2] = copies.masks
        return dict(zip(_BATCHED_KEYS, values))

    def model_attributes(self) -> dict[str, Any]:
        """The model attributes every adapter exposes as its own (``model_params``, ``params``
        the packed parameter vector, ``action_scale`` a copy, ``action_exponent``, ``dt``)."""
        return {"model_params": self.model_params, "params": self.core_params.model,
                "action_scale": self.action_scale.copy(),
                "action_exponent": self.action_exponent, "dt": self.dt}

    # --- the plant ---------------------------------------------------------------------------
    def plant(self, state: core.State) -> Plant:
        """The :class:`Plant` of the envs in core state ``state`` (copies of its arrays)."""
        n = state.x.shape[0]
        model = self.core_params.model
        return Plant(
            self.config, state.x.copy(), state.target[:, :3].copy(), state.target[:, 3:].copy(),
            np.broadcast_to(model[-1] if model.ndim == 2 else model, (n, L.PARAM_SIZE)),
            self.model_params, self.action_scale.copy(), self.action_exponent, self.dt,
            self.max_episode_steps,
        )
