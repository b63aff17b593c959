"""FormationMulti6DOF as a Stable-Baselines3 ``VecEnv`` with one row per follower: parameter
sharing (one policy acts for every follower) over ``num_formations`` formations of n followers,
``num_envs = num_formations * n`` rows (row g * n + i is follower i of formation g).

Each row is what agent ``follower_i`` of :func:`formation_env.multi.parallel_env` sees: the same
observation, reward and episode end (all followers of a formation end together; see that
docstring). SB3's conventions as :class:`formation_env.envs.sb3.FormationSB3VecEnv`: ``dones``
per row, an ended formation is reset within the step, ``terminal_observation``,
``TimeLimit.truncated`` (True for a follower truncated because the episode ended without its
own state ending it, or by the time limit) and ``episode`` ({"r", "l", "t"}, per follower) in
the infos. Seeding: formation g reset with ``seed`` gets ``seed + g``, the generator of the
ParallelEnv reset with that seed (so formation g's rows equal the ParallelEnv's episode bit for
bit)::

    from stable_baselines3 import PPO
    from formation_env.multi.vec import FormationMultiVecEnv

    venv = FormationMultiVecEnv(8, seed=0, formation="crossing")   # 24 rows
    PPO("MlpPolicy", venv).learn(1_000_000)
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from formation_env import core
from formation_env.envs.spec import Plant, generator
from formation_env.multi.batch import make_batch


class FormationMultiVecEnv(VecEnv):
    """``num_formations`` FormationMulti6DOF episodes as one SB3 ``VecEnv``, one row per
    follower (see the module docstring).

    Args:
        num_formations: an int >= 1.
        seed: seed of the first reset (formation g gets seed + g), an int >= 0 or None.
        **kwargs: as :func:`formation_env.multi.parallel_env` (and ``max_episode_steps``: an
            int >= 1, None or ``"task"``, as the single-follower VecEnv's).
    """

    def __init__(self, num_formations: int, seed: int | None = None, **kwargs):
        m = core.check_count(num_formations, "num_formations")
        self._first_seed = core.check_seed(seed)
        if kwargs.pop("render_mode", None) is not None:
            raise ValueError("FormationMultiVecEnv does not render (render_mode must be None)")
        self.render_mode = None
        self._batch = b = make_batch(m, **kwargs)
        self.num_formations, self.followers = m, b.n
        self.adapter_spec, self.config = b.spec, b.spec.config
        super().__init__(m * b.n, b.observation_space,
                         spaces.Box(-1.0, 1.0, (6,), dtype=np.float32))
        self._rngs: list[np.random.Generator | None] = [None] * m
        self._returns = np.zeros(m * b.n)
        self._t_start = time.time()

    def _generators(self, seed) -> None:
        for g in range(self.num_formations):
            if seed is not None or self._rngs[g] is None:
                self._rngs[g] = generator(None if seed is None else seed + g)[0]

    # --- SB3 VecEnv API ----------------------------------------------------------------------
    def reset(self):
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        if seed is None and self._first_seed is not None:
            seed, self._first_seed = self._first_seed, None
        self._generators(seed)
        self._reset_seeds()
        out = self._batch.reset(np.arange(self.num_formations), self._rngs)
        self._returns[:] = 0.0
        self.reset_infos = self._batch.infos(out)
        return out.observation

    def seed(self, seed: int | None = None):
        """Seeds of the next ``reset()`` (formation g gets seed + g); an int >= 0 or None."""
        seed = core.check_seed(seed)
        self._seeds = [seed] + [None] * (self.num_envs - 1)
        return [None if seed is None else seed + g for g in range(self.num_formations)]

    def step_async(self, actions: np.ndarray) -> None:
        a = core.check_action(actions, self.num_envs)
        if not np.isfinite(a).all():
            raise ValueError(core.nonfinite_action_message(a))
        self._actions = a

    def step_wait(self):
        b, n = self._batch, self.followers
        out = b.step(self._actions)
        done = out.terminated | out.truncated
        infos = b.infos(out)
        self._returns += out.reward
        obs = out.observation
        for i in range(self.num_envs):
            infos[i]["TimeLimit.truncated"] = bool(out.truncated[i])
        if out.ended.any():
            groups = np.flatnonzero(out.ended)
            lengths = b.steps[groups].tolist()
            now = round(time.time() - self._t_start, 6)
            new = b.reset(groups, [self._rngs[g] for g in groups])
            reset_infos = b.infos(new)
            obs = obs.copy()
            for k, g in enumerate(groups):
                for j, i in enumerate(range(g * n, (g + 1) * n)):
                    infos[i]["terminal_observation"] = out.observation[i].copy()
                    infos[i]["episode"] = {"r": round(float(self._returns[i]), 6),
                                           "l": lengths[k], "t": now}
                    self._returns[i] = 0.0
                    obs[i] = new.observation[k * n + j]
                    self.reset_infos[i] = reset_infos[k * n + j]
        return obs, out.reward.astype(np.float32), done, infos

    @property
    def plant(self) -> Plant:
        """Every follower's physical model and state, one row per follower (with
        ``scenario.navigation`` the measured states, as the single env's)."""
        return self.adapter_spec.plant(self._batch.pipeline.observed(self._batch.state))

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """Attributes shared by every row."""
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise NotImplementedError("FormationMultiVecEnv rows share one configuration")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        raise NotImplementedError(f"FormationMultiVecEnv has no per-env objects to call "
                                  f"{method_name!r} on")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]
