"""SAC + HER on FormationGoal6DOF-v0: the replay buffer and the policy's goal features.

* :class:`FormationHerReplayBuffer` -- SB3's ``HerReplayBuffer`` that keeps, of each stored
  info, only ``info["reward_inputs"]`` (37 floats: what ``compute_reward`` needs beyond the two
  goals), in one array: SB3's own buffer with ``copy_info_dict=True`` keeps every info dict
  (about 2 kB each) and deep-copies the sampled ones at every gradient step. The relabelled
  rewards are the same (``compute_reward`` takes the batched ``{"reward_inputs": (k, 37)}``).
  SB3's ``HerReplayBuffer`` works too: with ``replay_buffer_kwargs: {copy_info_dict: true}``
  (the infos), or with its default ``copy_info_dict: false`` in one process (the reward
  inputs then come from the env's memory of its steps,
  :data:`formation_env.envs.goal.TRANSITIONS`).
  Its ``sample`` draws SB3's batch bit for bit with one gather per stored array. With
  ``n_steps > 1`` (SB3 has no n-step Dict or HER buffer) it returns n-step returns, as SB3's
  ``NStepReplayBuffer`` does for flat observations: each relabelled transition's n rewards are
  ``compute_reward`` under its one relabelled goal, and ``discounts`` carries gamma^m for the
  bootstrap. The recipe's ``n_steps: 8`` goes there (``agents.hyperparams.split``).
* :class:`GoalFeaturesExtractor` -- the policy's input: the goal env's goal-free
  ``observation`` beside the features of ``Formation6DOF-v0``'s observation that depend on the
  goal (position error, error quaternion, fine position and attitude, the guidance errors of
  the reward), computed in the network from ``achieved_goal`` and ``desired_goal``, so that
  they are right for a relabelled goal too; and the desired goal itself (scaled). It keeps
  the features of its last two inputs: SAC's actor, critic and target critic each read the
  two batches of a gradient step.
"""

from __future__ import annotations

import inspect

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import DictReplayBufferSamples

from formation_env.config import RewardConfig
from formation_env.envs.goal import REWARD_INPUTS_SIZE


class _RewardInputStore:
    """The ``infos`` of a :class:`FormationHerReplayBuffer`: the reward inputs of each stored
    transition, (buffer_size, n_envs, REWARD_INPUTS_SIZE); indexing gives a batched info."""

    def __init__(self, buffer_size: int, n_envs: int):
        self.data = np.zeros((buffer_size, n_envs, REWARD_INPUTS_SIZE))

    def __setitem__(self, pos, infos):
        self.data[pos] = [info["reward_inputs"] for info in infos]

    def __getitem__(self, index):
        return {"reward_inputs": self.data[index]}


class FormationHerReplayBuffer(HerReplayBuffer):
    """``HerReplayBuffer`` for FormationGoal6DOF-v0 that stores only the reward inputs of each
    info (see the module docstring); the other arguments are ``HerReplayBuffer``'s
    (``copy_info_dict`` is always on: the reward needs the infos)."""

    def __init__(self, *args, copy_info_dict: bool = True, n_steps: int = 1,
                 gamma: float = 0.99, **kwargs):
        if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 1:
            raise ValueError(f"n_steps must be an integer >= 1 (1: one-step returns), got "
                             f"{n_steps!r}")
        if not (isinstance(gamma, float | int | np.floating) and 0.0 <= gamma <= 1.0):
            raise ValueError(f"gamma must be a number in [0, 1] (the model's), got {gamma!r}")
        super().__init__(*args, copy_info_dict=True, **kwargs)
        self.infos = _RewardInputStore(self.buffer_size, self.n_envs)
        self.n_steps, self.gamma = int(n_steps), float(gamma)

    def sample(self, batch_size: int, env=None) -> DictReplayBufferSamples:
        """``HerReplayBuffer.sample``, the same batch bit for bit (the same random draws, in
        the same order; real transitions first, then the relabelled ones), in one pass: each
        stored array is gathered once for the whole batch, with one flat index (SB3 gathers
        the real and the virtual part apart with two indices, then concatenates the tensors),
        and the reward inputs are not deep-copied (``compute_reward`` only reads them).

        With ``n_steps > 1``: n-step returns, as SB3's ``NStepReplayBuffer``, within the
        episode and under the sample's goal (see :meth:`_gather`)."""
        assert self.env is not None, "call set_env() first: the relabelled rewards need the env"
        is_valid = self.ep_length > 0
        if not np.any(is_valid):
            raise RuntimeError("Unable to sample before the end of the first episode: choose a "
                               "learning_starts above the episode length times n_envs")
        # the global generator, as SB3 (seeded by the model's seed)
        sampled = np.random.choice(np.flatnonzero(is_valid), size=batch_size, replace=True)  # noqa: NPY002
        n_virtual = int(self.her_ratio * batch_size)
        n_real = batch_size - n_virtual
        # flat indices (row * n_envs + env) into the arrays seen as (buffer_size * n_envs, ...):
        # one single-axis gather each, real transitions first
        flat = np.r_[sampled[n_virtual:], sampled[:n_virtual]]
        return self._gather(flat, n_real, env)

    def _gather(self, flat: np.ndarray, n_real: int, env) -> DictReplayBufferSamples:
        """The batch of transitions ``flat`` (real ones first, the relabelled ones from
        ``n_real`` on) with n-step returns: for a transition at step k of its episode, the
        discounted sum of the rewards of steps k .. k + m - 1, m = min(n_steps, steps left in
        the episode), the next observation of step k + m - 1, its done flag and the discount
        gamma^m of the bootstrap (SAC reads ``discounts``; None with one-step returns, as
        SB3's). A relabelled transition keeps its goal over the m steps: their rewards are
        ``compute_reward`` of each step's achieved pose and that goal (the stored rewards for
        the real ones). Only ended episodes are sampled (``HerReplayBuffer``'s rule), so the m
        steps never leave the episode. With ``n_steps = 1`` this is SB3's batch."""
        n = getattr(self, "n_steps", 1)  # (a buffer pickled before n_steps: one-step)
        rows, envs = np.divmod(flat, self.n_envs)
        offset = (rows - self.ep_start[rows, envs]) % self.buffer_size
        m = np.minimum(n, self.ep_length[rows, envs] - offset)  # >= 1
        seq = ((rows[:, None] + np.arange(n)) % self.buffer_size) * self.n_envs + envs[:, None]
        mask = np.arange(n) < m[:, None]  # (B, n): the steps of each return
        last = seq[np.arange(len(flat)), m - 1]
        goals = self._sample_goals(rows[n_real:], envs[n_real:])
        rewards = _rows(self.rewards, seq.ravel()).reshape(seq.shape)
        steps = seq[n_real:][mask[n_real:]]  # the relabelled transitions' steps ...
        step_goals = np.repeat(goals, m[n_real:], axis=0)  # ... each with its goal
        virtual = rewards[n_real:]
        virtual[mask[n_real:]] = self.env.env_method(
            "compute_reward", _rows(self.next_observations["achieved_goal"], steps), step_goals,
            {"reward_inputs": _rows(self.infos.data, steps)}, indices=[0],
        )[0].astype(np.float32)
        rewards = self._normalize_reward(rewards, env)
        if n > 1:
            rewards = np.sum(np.where(mask, rewards * self.gamma ** np.arange(n), 0.0), axis=1,
                             keepdims=True).astype(np.float32)
        obs = {key: _rows(v, flat) for key, v in self.observations.items()}
        next_obs = {key: _rows(v, last) for key, v in self.next_observations.items()}
        obs["desired_goal"][n_real:] = goals
        next_obs["desired_goal"][n_real:] = goals
        dones = _rows(self.dones, last) * (1 - _rows(self.timeouts, last))
        obs, next_obs = self._normalize_obs(obs, env), self._normalize_obs(next_obs, env)
        fresh = lambda v: self.to_torch(v, copy=False)  # noqa: E731  (gathered: fresh arrays)
        discounts = (self.gamma ** m).astype(np.float32).reshape(-1, 1) if n > 1 else None
        return DictReplayBufferSamples(
            observations={key: fresh(v) for key, v in obs.items()},
            actions=fresh(_rows(self.actions, flat)),
            next_observations={key: fresh(v) for key, v in next_obs.items()},
            dones=fresh(dones).reshape(-1, 1),
            rewards=fresh(rewards),
            discounts=None if discounts is None else fresh(discounts),
        )


#: The env's default guidance field (``reward.guidance_*``): the extractor's defaults.
_GUIDANCE = RewardConfig()

#: ``GoalFeaturesExtractor`` keyword -> the env config field it must equal (the features it
#: computes are the env's only with the env's scales and guidance field).
EXTRACTOR_FIELDS = {
    **{name: ("observation", name) for name in (
        "position_scale", "velocity_scale", "rate_scale", "fine_position", "fine_velocity",
        "fine_angle", "fine_rate", "clip")},
    **{name: ("reward", name) for name in (
        "guidance_position_gain", "guidance_max_speed", "guidance_attitude_gain",
        "guidance_max_rate")},
}


def check_extractor_kwargs(policy_kwargs: dict | None, config) -> None:
    """``ValueError`` where ``policy_kwargs`` uses :class:`GoalFeaturesExtractor` with a scale
    or guidance parameter (its ``features_extractor_kwargs``, or the default where not given)
    that differs from the env config's field (:data:`EXTRACTOR_FIELDS`): the features would
    not be the env's. Other extractors pass."""
    policy_kwargs = policy_kwargs or {}
    if policy_kwargs.get("features_extractor_class") is not GoalFeaturesExtractor:
        return
    given = dict(policy_kwargs.get("features_extractor_kwargs") or {})
    defaults = {k: v.default for k, v in
                inspect.signature(GoalFeaturesExtractor.__init__).parameters.items()}
    wrong = []
    for name, (section, field) in EXTRACTOR_FIELDS.items():
        value = given.get(name, defaults[name])
        env_value = getattr(getattr(config, section), field)
        if not np.isclose(value, env_value, rtol=1e-12, atol=0.0):
            wrong.append(f"policy_kwargs.features_extractor_kwargs.{name} = {value:g} "
                         f"{'(the default) ' if name not in given else ''}but the env's "
                         f"{section}.{field} = {env_value:g}")
    if wrong:
        raise ValueError("GoalFeaturesExtractor must compute the env's features: "
                         + "; ".join(wrong) + " (give the same value to both)")


def _rows(v: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """Rows ``flat`` of a (buffer_size, n_envs, ...) array seen as (buffer_size * n_envs, ...)."""
    return v.reshape(-1, *v.shape[2:])[flat]


def _conj_product_matrix() -> th.Tensor:
    """C (16, 4): conj(a) (x) b = (a_j b_k)_{jk} C (the Hamilton product, scalar first, as
    one matrix product of the 16 pairwise products)."""
    c = th.zeros(4, 4, 4)
    # conj(a) (x) b: e0 = a.b; e = a0 b_v - b0 a_v - a_v x b_v
    for k in range(4):
        c[k, k, 0] = 1.0
    for i, (j, k) in enumerate(((2, 3), (3, 1), (1, 2)), start=1):
        c[0, i, i], c[i, 0, i] = 1.0, -1.0
        c[j, k, i], c[k, j, i] = -1.0, 1.0
    return c.reshape(16, 4)


def _eta_sign(q: th.Tensor) -> th.Tensor:
    """(n, 1): -1 where the scalar part of q is negative, else 1."""
    return th.where(q[:, :1] < 0.0, -1.0, 1.0)


class GoalFeaturesExtractor(BaseFeaturesExtractor):
    """Features of a FormationGoal6DOF-v0 ``Dict`` observation (see the module docstring).

    Output (obs_dim + 32): the ``observation`` as it is; clip(e_p / position_scale, +-clip),
    the error quaternion conj(q_d) (x) q_r (eta >= 0), tanh(e_p / fine_position),
    tanh(phi / fine_angle), the guidance errors v - v_c and w_r - w_c (coarse, clipped, and
    fine, tanh) of the reward's guidance field, p_d / position_scale and q_d (eta >= 0). The
    scales and the guidance field are the env's defaults (``observation.*`` and ``reward.*``
    of :mod:`formation_env.config`); pass the env's values where a recipe changes them.
    """

    def __init__(self, observation_space: spaces.Dict, position_scale: float = 100.0,
                 velocity_scale: float = 0.3, rate_scale: float = 0.1, fine_position: float = 3.0,
                 fine_velocity: float = 0.03, fine_angle: float = 0.05, fine_rate: float = 0.003,
                 clip: float = 10.0,
                 guidance_position_gain: float = _GUIDANCE.guidance_position_gain,
                 guidance_max_speed: float = _GUIDANCE.guidance_max_speed,
                 guidance_attitude_gain: float = _GUIDANCE.guidance_attitude_gain,
                 guidance_max_rate: float = _GUIDANCE.guidance_max_rate):
        obs_dim = observation_space["observation"].shape[0]
        super().__init__(observation_space, obs_dim + 32)
        self.clip, self.position_scale = clip, position_scale
        # per column of the (n, 6) blocks [position | attitude] and [velocity | rate]
        three = lambda a, b: th.tensor([a] * 3 + [b] * 3, dtype=th.float32)  # noqa: E731
        buffers = {"conj_product": _conj_product_matrix(),
                   "gain": three(guidance_position_gain, guidance_attitude_gain),
                   "limit": three(guidance_max_speed, guidance_max_rate),
                   "fine_error": three(fine_position, fine_angle),
                   "rate_scale": three(velocity_scale, rate_scale),
                   "fine_rate": three(fine_velocity, fine_rate)}
        for name, value in buffers.items():  # not in the state dict: fixed by the arguments
            self.register_buffer(name, value, persistent=False)
        self._memo: list[tuple[tuple[th.Tensor, ...], th.Tensor]] = []

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        """The features of ``obs``; the same inputs as one of the last two calls (equal
        values: SB3 converts the float64 goals anew at each call) give that call's features
        again. An SAC gradient step passes each of its two batches (observations, next
        observations) to the actor, the critic and the target critic: 5 calls, 3 computed
        with ``share_features_extractor`` (the actor's and the critic's extractor one module;
        this one has no parameters), 4 without. Inputs that require a gradient are never
        served from the memo."""
        key = (obs["observation"], obs["achieved_goal"], obs["desired_goal"])
        for inputs, features in self._memo:
            if all(a.shape == b.shape and th.equal(a, b) for a, b in zip(inputs, key)):
                return features
        features = self._features(*key)
        if not any(t.requires_grad for t in key):  # copies: a caller may reuse its tensors
            self._memo = [(tuple(t.clone() for t in key), features), *self._memo[:1]]
        return features

    def _apply(self, fn, *args, **kwargs):
        self._memo = []  # a device or dtype change
        return super()._apply(fn, *args, **kwargs)

    def _features(self, o: th.Tensor, ag: th.Tensor, dg: th.Tensor) -> th.Tensor:
        """The features, in few batched operations (its cost is paid at every forward pass of
        the actor, the critics and the target critics): the position and attitude errors and
        the guidance errors each as one (n, 6) block, the quaternion product as a matrix."""
        c = self.clip
        e, q_d = ag[:, :3] - dg[:, :3], dg[:, 3:]
        q_e = (q_d[:, :, None] * ag[:, None, 3:]).flatten(1) @ self.conj_product
        q_e = q_e / (q_e.norm(dim=1, keepdim=True).clamp_min(1e-12) * _eta_sign(q_e))
        sn = q_e[:, 1:].norm(dim=1, keepdim=True)
        theta = 2.0 * th.atan2(sn, q_e[:, :1])
        error = th.cat([e, q_e[:, 1:] * (theta / sn.clamp_min(1e-12))], dim=1)  # e_p, phi
        size = th.cat([e.norm(dim=1, keepdim=True), theta], dim=1).repeat_interleave(3, dim=1)
        # v - v_c, w_r - w_c: the guidance command -sat(k e, limit), a torch copy of
        # formation_env.task.guidance.guidance_error (tests/task holds the two equal)
        gain = th.minimum(self.gain, self.limit / size.clamp_min(1e-12))
        g = o[:, :6] * self.rate_scale + gain * error
        return th.cat([
            o,
            (e / self.position_scale).clamp(-c, c),
            q_e,
            th.tanh(error / self.fine_error),
            (g / self.rate_scale).clamp(-c, c),
            th.tanh(g / self.fine_rate),
            (dg[:, :3] / self.position_scale).clamp(-c, c),
            q_d * _eta_sign(q_d),
        ], dim=1)
