"""n envs over the torch core, every state on the device: their counters, the time limit and an
auto-reset that never leaves the device (:class:`TorchBatch`).

Start states: a pool drawn on the numpy side. At :meth:`TorchBatch.reset` env i gets its own
numpy generator (``seed + i``, gymnasium's ``seeding.np_random``, as every adapter of the
package: :mod:`formation_env.envs.spec`) and ``pool_episodes`` start states are drawn from it
in episode order (:func:`formation_env.core.initial_from`, the generator the numpy batch
draws from), evaluated once (their start observations) and moved to the device. Episode k of
env i starts from pool entry ``k mod pool_episodes``: an auto-reset is a gather on the device,
no host round-trip and no synchronisation. Consequence: env i's first ``pool_episodes``
episodes start exactly where the numpy vector env's env i (seeded alike) starts its; after
that env i's starts repeat from its first (a cyclic pool: ``pool_episodes`` bounds the variety
of starts per env, and the memory the pool takes, (pool_episodes, n, 26 + 7 + obs_dim)).

Auto-reset is Gymnasium's ``SAME_STEP``: an env that terminates or reaches the time limit in a
step is reset within it; the step returns its start observation, the reward, ``terminated``
and ``truncated`` of its last step, and its last observation as ``final_obs``.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from formation_env import core
from formation_env.envs.spec import TASK_LIMIT, generator
from formation_env.torch_core import params as tparams
from formation_env.torch_core.step import (
    TorchState,
    TorchStep,
    evaluate_initial,
    state_of,
    step,
)
from formation_env.validation import check_count, check_seed


class Pool(NamedTuple):
    """Start states of ``K`` episodes of n envs on the device: x (K, 26, n), target (7 rows),
    shown (the measured start states), obs (K, n, obs_dim) float32 their start observations."""

    x: torch.Tensor
    target: torch.Tensor
    shown: torch.Tensor
    obs: torch.Tensor


class BatchStep(NamedTuple):
    """One step of a :class:`TorchBatch` (all on the device): obs (n, obs_dim) float32 (the
    start observation where an env was reset), reward (n,), terminated, truncated (n,) bool,
    final_obs (n, obs_dim) the observation before the resets (the last one of the envs that
    ended), done (n,) bool, and ``step`` the core's :class:`TorchStep` before the resets."""

    obs: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    final_obs: torch.Tensor
    done: torch.Tensor
    step: TorchStep


def _limit(config, max_episode_steps) -> int | None:
    if isinstance(max_episode_steps, str):
        if max_episode_steps != TASK_LIMIT:
            raise ValueError(f"max_episode_steps must be an int >= 1, None or {TASK_LIMIT!r}, "
                             f"got {max_episode_steps!r}")
        return config.task.max_episode_steps
    return check_count(max_episode_steps, "max_episode_steps", optional=True)


class TorchBatch:
    """n envs of one configuration on one device (see the module docstring).

    Args:
        num_envs: n >= 1.
        scenario: a scenario name, YAML path, mapping or EnvConfig (with ``overrides``).
        device: a torch device ("cpu", "cuda", ...); dtype: torch.float64 or torch.float32.
        max_episode_steps: the time limit (an int >= 1, None, or "task": the config's).
        pool_episodes: start states drawn ahead per env (>= 1; see the module docstring).
        check_actions: refuse a non-finite action with a ValueError (one device read a step).
    """

    def __init__(self, num_envs: int, scenario="default", device="cpu", dtype=torch.float64,
                 max_episode_steps=TASK_LIMIT, pool_episodes: int = 16,
                 check_actions: bool = False, **overrides):
        self.num_envs = n = check_count(num_envs, "num_envs")
        self.pool_episodes = check_count(pool_episodes, "pool_episodes")
        self.params = pr = tparams.make(scenario, device=device, dtype=dtype, **overrides)
        self.max_episode_steps = _limit(pr.config, max_episode_steps)
        self.check_actions = bool(check_actions)
        self.device = pr.device
        self.state: TorchState | None = None
        self.pool: Pool | None = None
        self.episode = torch.zeros(n, dtype=torch.int64, device=pr.device)
        self.steps = torch.zeros(n, dtype=torch.int64, device=pr.device)
        self._cols = torch.arange(n, device=pr.device)

    def draw_pool(self, seed: int | None) -> Pool:
        """Seed env i with ``seed + i`` (None: fresh entropy) and draw its pool."""
        n, k, pr = self.num_envs, self.pool_episodes, self.params
        seed = check_seed(seed)
        rngs = [generator(None if seed is None else seed + i)[0] for i in range(n)]
        st = core.initial_from([rngs[i] for _ in range(k) for i in range(n)], pr.base)
        start = evaluate_initial(state_of(st, pr), pr)  # row e n + i: episode e of env i

        def split(a):  # (F, k n) -> (k, F, n)
            return a.reshape(a.shape[0], k, n).permute(1, 0, 2).contiguous()

        obs = start.observation.reshape(k, n, -1)
        return Pool(split(start.state.x), split(start.state.target), split(start.state.shown),
                    obs)

    def reset(self, seed: int | None = None) -> torch.Tensor:
        """Seed and start every env (episode 0 of its pool); the observations (n, obs_dim)."""
        self.pool = p = self.draw_pool(seed)
        n, pr = self.num_envs, self.params
        z = torch.zeros(n, dtype=torch.int64, device=pr.device)
        self.state = TorchState(p.x[0].clone(), p.target[0].clone(), z.clone(),
                                torch.zeros(n, dtype=pr.dtype, device=pr.device), z.clone(),
                                p.shown[0].clone())
        self.episode.zero_()
        self.steps.zero_()
        return p.obs[0].clone()

    def _restart(self, res: TorchStep, done) -> tuple[TorchState, torch.Tensor]:
        """The state and observations after the envs ``done`` (a bool mask) start their next
        episode from the pool (on the device, whatever the mask)."""
        self.episode += done.long()
        e = self.episode % self.pool_episodes
        p, st, cols = self.pool, res.state, self._cols
        z = torch.zeros_like(st.held)
        new = TorchState(
            torch.where(done, p.x[e, :, cols].T, st.x),
            torch.where(done, p.target[e, :, cols].T, st.target),
            torch.where(done, z, st.held),
            torch.where(done, torch.zeros_like(st.delta_v), st.delta_v),
            torch.where(done, z, st.t),
            torch.where(done, p.shown[e, :, cols].T, st.shown))
        obs = torch.where(done[:, None], p.obs[e, cols], res.observation)
        return new, obs

    def step(self, action) -> BatchStep:
        """Step every env under ``action`` (n, 6) (a tensor on the device); the ended ones are
        reset within the step (``SAME_STEP``)."""
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        res = step(self.state, action, self.params, self.check_actions)
        self.steps += 1
        if self.max_episode_steps is None:
            truncated = torch.zeros_like(res.terminated)
        else:
            truncated = self.steps >= self.max_episode_steps
        done = res.terminated | truncated
        self.state, obs = self._restart(res, done)
        self.steps = torch.where(done, torch.zeros_like(self.steps), self.steps)
        return BatchStep(obs, res.reward, res.terminated, truncated, res.observation, done, res)
