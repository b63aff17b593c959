"""Formation6DOF-v0 as a Stable-Baselines3 ``VecEnv`` over the same batched core.

SB3's ``VecEnv`` is not Gymnasium's ``VectorEnv``: ``step`` returns ``(obs, rewards, dones,
infos)`` with ``dones = terminated | truncated``, ended envs are reset within the same step, the
last observation is in ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``
says whether the end was the time limit alone. This adapter does exactly what
``DummyVecEnv([lambda: Monitor(gym.make("Formation6DOF-v0", ...))] * n)`` does (seeded with
``seed``: env i gets ``seed + i``), with every env in one kernel call::

    from stable_baselines3 import PPO
    from formation_env.envs.sb3 import FormationSB3VecEnv

    venv = FormationSB3VecEnv(16, seed=0)            # scenario="seed", task={...}, ...
    PPO("MlpPolicy", venv, gamma=0.97).learn(1_000_000)

Like SB3's ``Monitor``, every ending env's info carries ``"episode": {"r", "l", "t"}`` (return,
length, seconds since construction), so SB3's ``ep_rew_mean`` logging works without a wrapper.
Wrapping it in ``VecMonitor`` is harmless (it overwrites ``"episode"`` with the same ``r``/``l``)
and silences ``evaluate_policy``'s "not wrapped with a Monitor" warning.

:class:`FormationGoalSB3VecEnv` is the same for ``FormationGoal6DOF-v0`` (``Dict``
observations, ``info["reward_inputs"]``, ``env_method("compute_reward", ...)`` for SB3's
``HerReplayBuffer``): what ``DummyVecEnv([lambda: gym.make("FormationGoal6DOF-v0", ...)] * n)``
does, bit for bit.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from formation_env import core
from formation_env.config import make_config
from formation_env.dynamics import layout as L
from formation_env.envs.batch import FormationBatch
from formation_env.envs.goal import TRANSITIONS, GoalSpec, goal_config
from formation_env.envs.spec import TASK_LIMIT, AdapterSpec, Plant

_MINIMAL_KEYS = ("is_success", "termination", "position_error", "attitude_error", "delta_v")
_PER_ENV = {"state": "x", "target": "target"}


class FormationSB3VecEnv(VecEnv):
    """``num_envs`` Formation6DOF envs as one SB3 ``VecEnv``.

    Args:
        num_envs: number of envs, an int >= 1.
        seed: seed of the first reset (env i gets seed + i), an int >= 0; ``None``: random.
            ``seed()`` sets the seeds of the next ``reset()``, as in SB3.
        max_episode_steps: time limit [steps], an int >= 1, ``None`` (no limit) or ``"task"``
            (the default: ``task.max_episode_steps``, 2000 by default).
        full_info: a bool (``TypeError`` otherwise): every info key of the single env
            (default); ``False`` keeps only ``is_success``, ``termination``,
            ``position_error``, ``attitude_error``, ``delta_v`` and the SB3 keys (cheaper with
            many envs).
        **env_kwargs: ``scenario`` and overrides, as for ``gym.make``.
    """

    def __init__(
        self,
        num_envs: int,
        seed: int | None = None,
        max_episode_steps: int | str | None = TASK_LIMIT,
        full_info: bool = True,
        **env_kwargs,
    ):
        num_envs = core.check_count(num_envs, "num_envs")
        seed = core.check_seed(seed)
        full_info = core.check_bool(full_info, "full_info")
        render_mode = env_kwargs.pop("render_mode", None)
        if render_mode is not None:
            raise ValueError("FormationSB3VecEnv does not render (render_mode must be None)")
        scenario = env_kwargs.pop("scenario", "default")
        self.config = make_config(scenario, **env_kwargs)
        self.adapter_spec = spec = AdapterSpec(self.config, max_episode_steps)
        self._batch = FormationBatch(spec, num_envs)
        self.render_mode = None
        super().__init__(self._batch.num_envs, spec.observation_space, spec.action_space)
        vars(self).update(spec.model_attributes())
        self.max_episode_steps = spec.max_episode_steps
        self.full_info = bool(full_info)
        if seed is not None:
            self.seed(seed)
        self._actions: np.ndarray | None = None
        self._returns = [0.0] * self.num_envs
        self._t_start = time.time()

    # --- SB3 VecEnv API ----------------------------------------------------------------------
    def reset(self):
        b = self._batch
        if any(o for o in self._options):
            raise ValueError("FormationSB3VecEnv takes no reset options")
        b.seed_envs(self._seeds)
        res = b.reset_all()
        self._reset_seeds()
        self._reset_options()
        self._returns = [0.0] * self.num_envs
        self.reset_infos = self._reset_infos(res)
        return self._observe(res)

    def seed(self, seed: int | None = None):
        """Seeds of the next ``reset()`` (env i gets seed + i), as in SB3; ``seed`` must be an
        int >= 0 or None (random)."""
        return super().seed(core.check_seed(seed))

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        b = self._batch
        before = self._before_step()
        res, trunc = b.step(self._actions)
        term = res.terminated
        done = term | trunc
        rewards = res.reward.astype(np.float32)
        infos = self._step_infos(res, before, ("TimeLimit.truncated", (trunc & ~term).tolist()))
        self._returns = [g + r for g, r in zip(self._returns, res.reward.tolist())]
        # fresh arrays: the batch's buffers are overwritten by the next step, and SB3's
        # algorithms keep the previous observations (DummyVecEnv returns a copy too)
        obs = self._observe(res)
        if done.any():
            idx = np.flatnonzero(done)
            lengths = b.steps[idx].tolist()
            sub = b.reset_rows(idx)
            now = round(time.time() - self._t_start, 6)
            reset_infos = self._reset_infos(sub)
            reset_obs = self._observe(sub)
            for k, i in enumerate(idx):
                infos[i]["terminal_observation"] = _row(obs, i)
                infos[i]["episode"] = {"r": round(self._returns[i], 6), "l": lengths[k],
                                       "t": now}
                self._returns[i] = 0.0
                _put_row(obs, i, reset_obs, k)
                self.reset_infos[i] = reset_infos[k]
        return obs, rewards, done, infos

    # --- what a subclass changes (FormationGoalSB3VecEnv) ------------------------------------
    def _observe(self, res: core.Step):
        """Fresh observations of the rows of ``res``."""
        return res.observation.copy()

    def _before_step(self):
        """What :meth:`_step_infos` needs of the state before the step."""
        return None

    def _step_infos(self, res: core.Step, before, extra) -> list[dict[str, Any]]:
        """The step's infos (``extra``: as for :meth:`_infos`)."""
        return self._infos(res, extra)

    def _reset_infos(self, res: core.Step) -> list[dict[str, Any]]:
        return self._infos(res)

    @property
    def plant(self) -> Plant:
        """The envs' physical model and state (:class:`~formation_env.envs.spec.Plant`)."""
        return self._batch.plant()

    def _infos(self, res, extra: tuple[str, list] | None = None) -> list[dict[str, Any]]:
        infos = self.adapter_spec.infos(res, extra)
        if not self.full_info:
            keys = _MINIMAL_KEYS if extra is None else (*_MINIMAL_KEYS, extra[0])
            infos = [{k: info[k] for k in keys} for info in infos]
        return infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """Per-env ``state`` (26,) and ``target`` (7,); any other attribute is shared by all."""
        idx = list(self._get_indices(indices))
        if attr_name in _PER_ENV:
            arr = getattr(self._batch.state, _PER_ENV[attr_name])
            return [arr[i].copy() for i in idx]
        value = getattr(self, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise NotImplementedError(
            "FormationSB3VecEnv envs share one configuration; build a new one with other kwargs"
        )

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        raise NotImplementedError(
            f"FormationSB3VecEnv has no per-env objects to call {method_name!r} on"
        )

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]


def _row(obs, i: int):
    """A copy of row i of an observation batch (an array or a dict of arrays)."""
    if isinstance(obs, dict):
        return {k: v[i].copy() for k, v in obs.items()}
    return obs[i].copy()


def _put_row(obs, i: int, rows, k: int) -> None:
    """Row i of the batch ``obs`` := row k of ``rows`` (arrays, or dicts of arrays)."""
    if isinstance(obs, dict):
        for key, v in obs.items():
            v[i] = rows[key][k]
    else:
        obs[i] = rows[k]


class FormationGoalSB3VecEnv(FormationSB3VecEnv):
    """``num_envs`` FormationGoal6DOF-v0 envs as one SB3 ``VecEnv`` over the batched core: what
    ``DummyVecEnv([lambda: gym.make("FormationGoal6DOF-v0", ...)] * n)`` gives (the ``Dict``
    observations, ``info["reward_inputs"]`` in every step's and reset's info, the terminal
    observation a dict), bit for bit, with every env in one kernel call; see
    :class:`~formation_env.envs.goal.FormationGoal6DOFEnv` for the env and
    :class:`FormationSB3VecEnv` for the arguments and the SB3 conventions.

    ``env_method("compute_reward", achieved_goal, desired_goal, info)`` (and
    ``compute_terminated`` / ``compute_truncated``) -- what SB3's ``HerReplayBuffer`` calls --
    returns one result per index, the env's own (the envs share one configuration); other
    methods are refused as in :class:`FormationSB3VecEnv`.
    """

    GOAL_METHODS = ("compute_reward", "compute_terminated", "compute_truncated")

    def __init__(self, num_envs: int, seed: int | None = None,
                 max_episode_steps: int | str | None = TASK_LIMIT, full_info: bool = True,
                 **env_kwargs):
        scenario = env_kwargs.pop("scenario", "default")
        render_mode = env_kwargs.pop("render_mode", None)
        super().__init__(num_envs, seed, max_episode_steps, full_info, render_mode=render_mode,
                         scenario=goal_config(scenario, **env_kwargs))
        self.goal_spec = GoalSpec(self.adapter_spec)
        self.observation_space = self.goal_spec.observation_space

    def _observe(self, res: core.Step):
        return self.goal_spec.observation(res.observation, res.state.x, res.state.target)

    def _before_step(self):
        b = self._batch
        if b.state is None:
            return None
        return b.state.x[:, L.P].copy(), b.steps.copy()

    def _step_infos(self, res: core.Step, before, extra) -> list[dict[str, Any]]:
        infos = self._infos(res, extra)
        p_before, t0 = before
        action = core.check_action(self._actions, self.num_envs)
        nonfinite = (res.reason & core.NONFINITE) != 0  # the bit, not the info's string
        inputs = GoalSpec.reward_inputs(res.state.x, p_before, action, t0, nonfinite)
        for info, row in zip(infos, inputs):
            info["reward_inputs"] = row
        # every row stepped (SB3 resets in the same step): what stock HerReplayBuffer looks up
        TRANSITIONS.record(GoalSpec.achieved_goal(res.state.x), inputs)
        return infos

    def _reset_infos(self, res: core.Step) -> list[dict[str, Any]]:
        infos = self._infos(res)
        for info, row in zip(infos, GoalSpec.reset_inputs(res.state.x)):
            info["reward_inputs"] = row
        return infos

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        if method_name in self.GOAL_METHODS:
            method = getattr(self.goal_spec, method_name)
            return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]
        return super().env_method(method_name, *method_args, indices=indices, **method_kwargs)
