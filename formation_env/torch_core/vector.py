"""Formation6DOF-v0 as a Gymnasium vector env that takes and returns torch tensors on its
device: :class:`TorchVectorEnv`, over :class:`formation_env.torch_core.batch.TorchBatch`.

Gymnasium 1.x lets a ``VectorEnv`` return any array type (its own ``NumpyToTorch`` and
``JaxToTorch`` wrappers do), so this is a ``gymnasium.vector.VectorEnv`` whose observations,
rewards, flags and infos are tensors on ``device``; the spaces are the numpy env's (float32
Boxes: bounds and shapes, for a learner to size its networks). A learner on the same device
reads them without a copy (:mod:`agents.torch_ppo`). docs/gpu.md says why this and not an SB3
``VecEnv`` (numpy in, numpy out: a host round-trip every step) or TorchRL's ``EnvBase``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from formation_env.config import make_config
from formation_env.envs.spec import TASK_LIMIT, AdapterSpec
from formation_env.torch_core.batch import TorchBatch


class TorchVectorEnv(VectorEnv):
    """``num_envs`` Formation6DOF-v0 envs stepped by the torch core on ``device``.

    ``reset(seed=None)`` -> ``(obs, info)``; ``step(actions)`` -> ``(obs, reward, terminated,
    truncated, info)``: obs (n, obs_dim) float32, reward (n,) in the core's dtype, terminated
    and truncated (n,) bool, all on ``device``; ``actions`` a (n, 6) floating tensor on
    ``device`` (or anything numpy reads). Auto-reset is ``SAME_STEP``: an env that ends in a
    step is reset within it, ``info["final_obs"]`` (n, obs_dim) holds the observations before
    the resets (valid where ``info["_final_obs"]``, the envs that ended). ``info`` also holds
    ``is_success`` (n,) bool and ``reason`` (n,) int64 (the termination bit flags) of the step
    before the resets. Nothing is read back to the host.

    Args:
        num_envs: n >= 1; device: a torch device; dtype: torch.float64 (default) or
            torch.float32.
        max_episode_steps: the time limit (an int >= 1, None, or "task").
        pool_episodes: start states per env drawn ahead (see :mod:`.batch`).
        check_actions: refuse a non-finite action (one device read per step).
        scenario, **overrides: as for ``gym.make("Formation6DOF-v0", ...)``.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [],
                                          "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, device="cpu", dtype=torch.float64,
                 max_episode_steps=TASK_LIMIT, pool_episodes: int = 16,
                 check_actions: bool = False, scenario="default", **overrides):
        self.config = make_config(scenario, **overrides)
        self._batch = TorchBatch(num_envs, self.config, device=device, dtype=dtype,
                                 max_episode_steps=max_episode_steps,
                                 pool_episodes=pool_episodes, check_actions=check_actions)
        spec = AdapterSpec(self.config, self._batch.max_episode_steps)
        self.num_envs = self._batch.num_envs
        self.device = self._batch.device
        self.dtype = self._batch.params.dtype
        self.max_episode_steps = self._batch.max_episode_steps
        self.render_mode = None
        self.single_observation_space = spec.observation_space
        self.single_action_space = spec.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    @property
    def params(self):
        """The core's :class:`formation_env.torch_core.params.TorchParams`."""
        return self._batch.params

    @property
    def state(self):
        """The envs' :class:`formation_env.torch_core.step.TorchState` (on the device)."""
        return self._batch.state

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Seed env i with ``seed + i`` (None: fresh entropy) and start every env."""
        if options:
            raise ValueError(f"options must be None or empty (the torch env resets all envs), "
                             f"got {options!r}")
        with torch.no_grad():
            obs = self._batch.reset(seed)
        return obs, {}

    def step(self, actions):
        with torch.no_grad():
            b = self._batch.step(actions)
        info = {"final_obs": b.final_obs, "_final_obs": b.done,
                "is_success": b.step.is_success, "reason": b.step.reason}
        return b.obs, b.reward, b.terminated, b.truncated, info

    def render(self):
        return None
