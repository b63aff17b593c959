"""Formation6DOF-v0 as a hand-batched ``gymnasium.vector.VectorEnv`` (the registered
``vector_entry_point``): all envs advance in one call of the compiled kernel."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from formation_env import core, validation
from formation_env.config import EnvConfig, make_config
from formation_env.envs.batch import RECORD_COLS, FormationBatch, take
from formation_env.envs.spec import TASK_LIMIT, AdapterSpec, Plant


class Formation6DOFVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~formation_env.envs.formation.Formation6DOFEnv` (whose
    docstring is the spec) stepped together.

    ``gym.make_vec("Formation6DOF-v0", num_envs=256, vectorization_mode="vector_entry_point")``
    builds it. Env i reset with ``seed`` gets ``seed + i`` and then produces exactly (bit for bit)
    what ``gym.make("Formation6DOF-v0")`` reset with ``seed + i`` produces -- observations,
    rewards, terminations, truncations and infos, in ``SyncVectorEnv``'s batched-info layout
    (each key an array with a ``_key`` mask).

    Auto-reset follows Gymnasium 1.x (``autoreset_mode``, as ``SyncVectorEnv`` and
    ``CartPoleVectorEnv`` do):

    * ``NEXT_STEP`` (default): the step after an env ends resets it, ignoring its action and
      returning its start observation with reward 0, ``terminated = truncated = False``.
    * ``SAME_STEP``: an ending env is reset within the step; its last observation and info are
      in ``info["final_obs"]`` and ``info["final_info"]`` (masks ``_final_obs``, ``_final_info``).
    * ``DISABLED``: the caller resets ended envs with ``reset(options={"reset_mask": mask})``.

    Every array that ``step`` and ``reset`` return, the info's included, is fresh: the env
    never writes it again, so a caller may keep observations and infos across steps (as
    ``SyncVectorEnv`` with ``copy=True``). The envs step into reused buffers
    (:func:`formation_env.core.step_into`) and copy out what they hand out, in one compiled pass.

    ``reset(seed=..., options=...)``: ``seed`` an int >= 0 (env i gets seed + i), a list of
    ``num_envs`` ints >= 0 or Nones, or None; ``options`` None or a dict with the one key
    ``"reset_mask"`` (a bool array (num_envs,)). Anything else is a ``TypeError`` or
    ``ValueError`` that names the argument.

    Args:
        num_envs: number of envs, an int >= 1.
        max_episode_steps: time limit, an int >= 1, None (no limit) or ``"task"`` (the
            default: ``task.max_episode_steps``, 2000 by default); ``make_vec(...,
            max_episode_steps=N)`` passes N.
        render_mode: must be ``None`` (render a single env instead).
        autoreset_mode: an :class:`~gymnasium.vector.AutoresetMode` or its value string.
        scenario, **overrides: as for the single env.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | str | None = TASK_LIMIT,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        scenario: str | EnvConfig | dict = "default",
        **overrides,
    ):
        if render_mode is not None:
            raise ValueError("Formation6DOFVectorEnv does not render (render_mode must be None); "
                             "render a single env from gym.make instead")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = make_config(scenario, **overrides)
        self.render_mode = None
        self.adapter_spec = spec = AdapterSpec(self.config, max_episode_steps)
        self._batch = FormationBatch(spec, num_envs)
        self.num_envs = self._batch.num_envs
        self.max_episode_steps = spec.max_episode_steps
        self.single_observation_space = spec.observation_space
        self.single_action_space = spec.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        vars(self).update(spec.model_attributes())
        self._info = spec.batched_info
        self._info_of = spec.batched_info_of
        self._prev_done = np.zeros(self.num_envs, dtype=np.bool_)
        self._any_done = False  # self._prev_done.any()
        self._obs: np.ndarray | None = None

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """The seed of each env's generator."""
        return tuple(self._batch.seeds)

    @property
    def plant(self) -> Plant:
        """The envs' physical model and state (:class:`~formation_env.envs.spec.Plant`)."""
        return self._batch.plant()

    @property
    def state(self) -> np.ndarray:
        """Physical states (num_envs, 26) [SI] (a copy)."""
        return self._batch.state.x.copy()

    @property
    def target_p(self) -> np.ndarray:
        return self._batch.state.target[:, :3].copy()

    @property
    def target_q(self) -> np.ndarray:
        return self._batch.state.target[:, 3:].copy()

    @property
    def steps(self) -> np.ndarray:
        """Steps taken in each env's current episode."""
        return self._batch.steps.copy()

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ):
        options = core.check_options(options, ("reset_mask",))
        mask = options.get("reset_mask")
        n = self.num_envs
        if mask is not None and not (
            isinstance(mask, np.ndarray) and mask.shape == (n,) and mask.dtype == np.bool_
        ):
            if isinstance(mask, np.ndarray):
                got = f"an array of dtype {mask.dtype} and shape {mask.shape}"
            else:
                got = f"{type(mask).__name__} {validation.short(mask)}"
            raise ValueError(
                f"options['reset_mask'] must be a bool array of shape ({n},), got {got}"
            )
        b = self._batch
        seeds = b.seed_list(seed)  # validated before anything changes
        if mask is None or b.state is None:
            b.seed_envs(seeds)
            res = b.reset_all()
            self._prev_done[:] = False
            self._any_done = False
            self._obs = res.observation
            return self._obs.copy(), self._info(self.num_envs, None, res)
        if not mask.any():
            raise ValueError("options['reset_mask'] must contain at least one True value")
        idx = np.flatnonzero(mask)
        if seed is not None:
            b.seed_envs([seeds[i] if mask[i] else None for i in range(n)])
        res = b.reset_rows(idx)
        self._prev_done[idx] = False
        self._any_done = bool(self._prev_done.any())
        obs = self._obs.copy()
        obs[idx] = res.observation
        self._obs = obs
        return obs.copy(), self._info(self.num_envs, idx, res)

    def step(self, actions):
        # The batch's Step lives in buffers that the next step overwrites: everything handed
        # out is a copy (the common case's copies all made in one compiled pass, Copies).
        b = self._batch
        mode = self.autoreset_mode
        if self._any_done and mode is not AutoresetMode.SAME_STEP:
            if mode is AutoresetMode.DISABLED:
                raise RuntimeError(
                    f"envs {np.flatnonzero(self._prev_done).tolist()} have ended; with "
                    "autoreset_mode DISABLED reset them with reset(options={'reset_mask': mask})"
                )
            return self._step_resetting(actions)
        res, c = b.step_copied(actions)
        if mode is AutoresetMode.SAME_STEP:
            if c.any_done:
                return self._same_step_resets(res, c)
        elif c.any_done:
            self._prev_done = c.terminated | c.truncated
            self._any_done = True
        self._obs = res.observation  # the latest observations, until the next step
        return c.observation, c.reward, c.terminated, c.truncated, self._info_of(c, res.reason)

    def _step_resetting(self, actions):
        """A NEXT_STEP step after some envs ended: those are reset, their actions ignored."""
        b = self._batch
        skip = self._prev_done
        res, c = b.step_copied(actions, skip)
        idx = np.flatnonzero(skip)
        sub = b.reset_rows(idx)
        reason = res.reason.copy()
        _put_rows(c, idx, sub)  # the copies are fresh: their reset rows are written in place
        reason[idx] = sub.reason
        self._prev_done = done = c.terminated | c.truncated
        self._any_done = bool(done.any())
        self._obs = c.observation.copy()
        return c.observation, c.reward, c.terminated, c.truncated, self._info_of(c, reason)

    def _same_step_resets(self, res, c):
        """A SAME_STEP step in which envs ended: their last observations and infos go into
        ``final_obs`` and ``final_info``, and they are reset."""
        b = self._batch
        n = self.num_envs
        idx = np.flatnonzero(c.terminated | c.truncated)
        final_obs = np.full(n, None, dtype=object)
        for i in idx:
            final_obs[i] = c.observation[i]
        fmask = np.zeros(n, dtype=np.bool_)
        fmask[idx] = True
        info = {"final_obs": final_obs, "_final_obs": fmask.copy(),
                "final_info": self._info(n, idx, take(res, idx)), "_final_info": fmask.copy()}
        res = _merge(res, idx, b.reset_rows(idx))  # fresh arrays
        info.update(self._info(n, None, res))
        self._obs = res.observation
        return res.observation.copy(), c.reward, c.terminated, c.truncated, info

    def render(self):
        return None


def _put_rows(c, idx, sub):
    """Write the start of a new episode of envs ``idx`` (``sub``, a Step of len(idx) rows) into
    the rows ``idx`` of the fresh :class:`~formation_env.envs.batch.Copies` ``c``: its start
    observation and info, reward 0 and ``terminated = truncated = False``."""
    st = sub.state
    c.observation[idx] = sub.observation
    c.reward[idx] = 0.0
    c.terminated[idx] = False
    c.truncated[idx] = False
    c.record[:, idx] = sub.record[:, RECORD_COLS].T
    c.delta_v[idx] = st.delta_v
    c.is_success[idx] = sub.is_success
    c.x[idx] = st.x
    c.target[idx] = st.target


def _merge(res, idx, sub):
    """``res`` with rows ``idx`` replaced by those of ``sub`` (a Step of len(idx) rows)."""
    out = []
    for a, s in zip(res[1:], sub[1:]):
        a = a.copy()
        a[idx] = s
        out.append(a)
    st, ss = res.state, sub.state
    fields = []
    for a, s in zip(st, ss):
        a = a.copy()
        a[idx] = s
        fields.append(a)
    return type(res)(type(st)(*fields), *out)
