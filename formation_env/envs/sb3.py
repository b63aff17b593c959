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
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from formation_env import core
from formation_env.config import make_config
from formation_env.envs.batch import make_batch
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
        self._batch = make_batch(spec, num_envs)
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
        self.reset_infos = self._infos(res)
        return res.observation.copy()

    def seed(self, seed: int | None = None):
        """Seeds of the next ``reset()`` (env i gets seed + i), as in SB3; ``seed`` must be an
        int >= 0 or None (random)."""
        return super().seed(core.check_seed(seed))

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        b = self._batch
        res, trunc = b.step(self._actions)
        term = res.terminated
        done = term | trunc
        rewards = res.reward.astype(np.float32)
        infos = self._infos(res, ("TimeLimit.truncated", (trunc & ~term).tolist()))
        self._returns = [g + r for g, r in zip(self._returns, res.reward.tolist())]
        # a copy: the batch's buffers are overwritten by the next step, and SB3's algorithms
        # keep the previous observations (DummyVecEnv returns a copy too)
        obs = res.observation.copy()
        if done.any():
            idx = np.flatnonzero(done)
            lengths = b.steps[idx].tolist()
            sub = b.reset_rows(idx)
            now = round(time.time() - self._t_start, 6)
            reset_infos = self._infos(sub)
            for k, i in enumerate(idx):
                infos[i]["terminal_observation"] = res.observation[i].copy()
                infos[i]["episode"] = {"r": round(self._returns[i], 6), "l": lengths[k],
                                       "t": now}
                self._returns[i] = 0.0
                obs[i] = sub.observation[k]
                self.reset_infos[i] = reset_infos[k]
        return obs, rewards, done, infos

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
