"""The adapters of the docking task: ``FormationDock6DOF-v0`` (a Gymnasium env), its native
vector env and an SB3 ``VecEnv``, each the batch of :mod:`formation_env.dock.batch` with 1 or n
rows (so the same bits: env i of a vector env reset with ``seed`` equals a single env reset
with ``seed + i``)."""

from __future__ import annotations

import time
from types import SimpleNamespace
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from formation_env import validation
from formation_env.dock.batch import DockBatch
from formation_env.dock.config import make_dock_config
from formation_env.task import docking_terms as DT

DOCK_ENV_ID = "FormationDock6DOF-v0"


def _spaces(config):
    low, high = DT.observation_bounds(config.observation.clip)
    return (spaces.Box(low, high, dtype=np.float32),
            spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32))


def _generator(seed):
    return gym.utils.seeding.np_random(seed)[0]


class FormationDock6DOFEnv(gym.Env):
    """Dock a chaser spacecraft to a target's port: a held, inertially fixed or tumbling
    target, an approach corridor, a keep-out sphere and a closing-speed limit, in the full
    nonlinear 6-DOF relative model of ``Formation6DOF-v0`` (J2, drag, gravity gradient).

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: the chaser's force (its body axes: the thrusters) and torque
    in units of the limits (``scenario.actuators``: 5 N and 0.05 N m per axis by default),
    mapped by ``sign(a) |a|^k`` (``action_exponent``).

    ## Observation Space
    ``Box((43,), float32)``, :data:`formation_env.task.docking_terms.OBSERVATION`: the port
    offset, its rate and its guidance error (chaser body axes, coarse and tanh-fine), the
    attitude error quaternion from the docked attitude, the relative rate and its guidance
    error, the port axis and the target's rotation (chaser axes), the corridor features (axial
    distance, lateral offset, corridor ratio, the frame blend sigma, closing speed over its
    limit) and the time to go.

    ## Rewards
    The guidance-matching terms of :class:`~formation_env.dock.config.DockRewardConfig` (the
    velocity along a corridor-following field and the rate toward the docked attitude), range
    and attitude kernels, the effort term, a time cost -r_max per step (no step pays); a failure
    pays (min(r, 0) - r_max) / (1 - gamma),
    docking + dock_bonus r_max / (1 - gamma) (2 by default).

    ## Episode End
    Terminated on docking (``info["is_success"]``) or on a reason of
    :data:`formation_env.task.docking.REASONS` (``info["termination"]``): collision (contact
    outside the gate), keep_out, corridor, speed, escape, tumbling, nonfinite; every substep's
    chord is checked, not only the step's end. Truncated at ``docking.max_episode_steps``.

    ## Info
    The port-relative figures (``range``, ``axial``, ``lateral``, ``closing_speed``,
    ``attitude_error``, ``rate_error``), ``delta_v``, the reward terms, the contact's
    (``event_time``, ``contact_lateral``, ``contact_speed``) and the shield's. With
    ``env.unwrapped.batch.info_state = True`` (off by default; the vector envs' ``batch``
    likewise) every info also carries ``info["state"]``: the physical state (26,) in SI units
    (the physics core's layout, as ``Formation6DOF-v0``'s info has it; the target is the
    leader, the chaser the follower) after the step or the reset, what
    ``formation-evaluate --rerun`` replays.

    ## Arguments
    ``gym.make("FormationDock6DOF-v0", config=None, render_mode=None, **sections)``: ``config``
    a :class:`~formation_env.dock.config.DockConfig` or mapping; the sections ``scenario``,
    ``docking``, ``reward``, ``observation`` as mappings merged key by key
    (``docking={"target_attitude": "tumbling", "tumble_rate_deg": 2.0}``).
    ``reset(options={"state": x})`` starts from a physical state x (26,).

    ## Version History
    * v0: the first version. Later in v0, the opt-in ``info["state"]`` (``batch.info_state``,
      for the replays of ``formation-evaluate --rerun``) was added; the default infos, the
      observation, reward and dynamics are unchanged.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, config=None, render_mode: str | None = None, **sections):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None ({DOCK_ENV_ID} does not render yet; "
                             f"replay an episode with formation-evaluate --rerun), got "
                             f"{render_mode!r}")
        self.config = make_dock_config(config, **sections)
        self.render_mode = None
        self.observation_space, self.action_space = _spaces(self.config)
        self._batch = DockBatch(self.config, 1)
        self._started = False

    @property
    def batch(self) -> DockBatch:
        """The env's one-row :class:`~formation_env.dock.batch.DockBatch` (its state, its
        parameters)."""
        return self._batch

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = validation.check_seed(seed)
        options = validation.check_options(options, ("state",))
        x0 = options.get("state")
        if x0 is not None:
            x0 = validation.check_state(x0, SimpleNamespace(model=self._batch.dp.model),
                                        "options['state']", single=True)
        super().reset(seed=seed)
        b = self._batch
        b.rngs[0] = self.np_random
        obs, infos = b.reset_rows([0])
        if x0 is not None:
            obs, infos = b.set_rows([0], x0)
        self._started = True
        return obs[0], infos[0]

    def step(self, action):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        action = validation.check_action(action, 1, single=True)
        res = self._batch.step(action)
        return (res.observation[0], float(res.reward[0]), bool(res.terminated[0]),
                bool(res.truncated[0]), res.infos[0])


class FormationDock6DOFVectorEnv(VectorEnv):
    """``num_envs`` docking envs stepped as one batch (``gym.make_vec("FormationDock6DOF-v0",
    num_envs=n, vectorization_mode="vector_entry_point")``): env i reset with ``seed`` gets
    ``seed + i`` and then equals, bit for bit, a single env reset with ``seed + i``. Auto-reset
    ``NEXT_STEP`` (the default: the step after an env ends resets it, its action ignored,
    reward 0) or ``SAME_STEP`` (``info["final_obs"]``, ``info["final_info"]``); infos in
    ``SyncVectorEnv``'s batched layout."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [],
                                          "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, config=None, render_mode: str | None = None,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP, **sections):
        if render_mode is not None:
            raise ValueError("FormationDock6DOFVectorEnv does not render (render_mode must be "
                             "None)")
        self.num_envs = validation.check_count(num_envs, "num_envs")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}"
                             f", got {autoreset_mode!r}") from None
        if self.autoreset_mode is AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode DISABLED is not supported by the docking vector "
                             "env; use next_step or same_step")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = make_dock_config(config, **sections)
        self.render_mode = None
        self.single_observation_space, self.single_action_space = _spaces(self.config)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._batch = DockBatch(self.config, self.num_envs)
        self._done = np.zeros(self.num_envs, dtype=np.bool_)
        self._started = False

    @property
    def batch(self) -> DockBatch:
        return self._batch

    def _infos(self, rows: list[dict], idx) -> dict:
        out: dict = {}
        for k, info in zip(idx, rows, strict=True):
            out = self._add_info(out, info, int(k))
        return out

    def reset(self, *, seed=None, options=None):
        validation.check_options(options, ())
        n = self.num_envs
        if isinstance(seed, list | tuple):
            if len(seed) != n:
                raise ValueError(f"seed must be an int, None or a list of {n} seeds, got "
                                 f"{len(seed)}")
            seeds = [validation.check_seed(s) for s in seed]
        else:
            s0 = validation.check_seed(seed)
            seeds = [None if s0 is None else s0 + i for i in range(n)]
        b = self._batch
        for i, s in enumerate(seeds):
            if s is not None or b.rngs[i] is None:
                b.rngs[i] = _generator(s)
        obs, infos = b.reset_rows(np.arange(n))
        self._done[:] = False
        self._started = True
        return obs, self._infos(infos, range(n))

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        b = self._batch
        res = b.step(actions)
        obs, rew = res.observation, res.reward.copy()
        term, trunc = res.terminated.copy(), res.truncated.copy()
        infos = list(res.infos)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP and self._done.any():
            idx = np.flatnonzero(self._done)
            sub_obs, sub_infos = b.reset_rows(idx)
            obs[idx] = sub_obs
            rew[idx], term[idx], trunc[idx] = 0.0, False, False
            for k, i in enumerate(idx):
                infos[i] = sub_infos[k]
        done = term | trunc
        info = self._infos(infos, range(self.num_envs))
        if self.autoreset_mode is AutoresetMode.SAME_STEP and done.any():
            idx = np.flatnonzero(done)
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in idx:
                final_obs[i] = obs[i].copy()
            sub_obs, sub_infos = b.reset_rows(idx)
            obs[idx] = sub_obs
            for k, i in enumerate(idx):
                infos[i] = sub_infos[k]
            mask = np.zeros(self.num_envs, dtype=np.bool_)
            mask[idx] = True
            info = self._infos(infos, range(self.num_envs))
            info.update(final_obs=final_obs, _final_obs=mask,
                        final_info=self._infos([res.infos[i] for i in idx], idx),
                        _final_info=mask.copy())
        self._done = done
        return obs, rew, term, trunc, info


class FormationDockSB3VecEnv(VecEnv):
    """``num_envs`` docking envs as one SB3 ``VecEnv`` (auto-reset in the step, the last
    observation in ``info["terminal_observation"]``, ``TimeLimit.truncated`` and an
    ``episode`` record as ``VecMonitor`` writes it).

    Args:
        num_envs: an int >= 1. seed: the first reset's seed (env i gets seed + i) or None.
        config, **sections: as for the single env.
    """

    def __init__(self, num_envs: int, seed: int | None = None, config=None, **sections):
        num_envs = validation.check_count(num_envs, "num_envs")
        sections.pop("render_mode", None)
        self.config = make_dock_config(config, **sections)
        obs_space, act_space = _spaces(self.config)
        self.render_mode = None  # read by VecEnv.__init__
        super().__init__(num_envs, obs_space, act_space)
        self._batch = DockBatch(self.config, num_envs)
        if seed is not None:
            self.seed(validation.check_seed(seed))
        self._actions = None
        self._returns = np.zeros(num_envs)
        self._t0 = time.time()

    @property
    def batch(self) -> DockBatch:
        return self._batch

    def reset(self):
        b = self._batch
        for i, s in enumerate(self._seeds):
            if s is not None or b.rngs[i] is None:
                b.rngs[i] = _generator(s)
        self._reset_seeds()
        self._reset_options()
        obs, infos = b.reset_rows(np.arange(self.num_envs))
        self.reset_infos = infos
        self._returns[:] = 0.0
        return obs

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        b = self._batch
        res = b.step(self._actions)
        obs = res.observation
        done = res.terminated | res.truncated
        self._returns += res.reward
        infos = res.infos
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(res.truncated[i] and not res.terminated[i])
        if done.any():
            idx = np.flatnonzero(done)
            lengths = b.t[idx].tolist()
            sub_obs, sub_infos = b.reset_rows(idx)
            now = round(time.time() - self._t0, 6)
            for k, i in enumerate(idx):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["episode"] = {"r": round(float(self._returns[i]), 6),
                                       "l": lengths[k], "t": now}
                self._returns[i] = 0.0
                obs[i] = sub_obs[k]
                self.reset_infos[i] = sub_infos[k]
        return obs, res.reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        raise AttributeError(f"FormationDockSB3VecEnv has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))
