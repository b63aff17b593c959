"""SAC + HER on FormationGoal6DOF-v0: the replay buffer and the policy's goal features.

* :class:`FormationHerReplayBuffer` -- SB3's ``HerReplayBuffer`` that keeps, of each stored
  info, only ``info["reward_inputs"]`` (37 floats: what ``compute_reward`` needs beyond the two
  goals), in one array: SB3's own buffer with ``copy_info_dict=True`` keeps every info dict
  (about 2 kB each) and deep-copies the sampled ones at every gradient step. The relabelled
  rewards are the same (``compute_reward`` takes the batched ``{"reward_inputs": (k, 37)}``).
  SB3's ``HerReplayBuffer`` with ``replay_buffer_kwargs: {copy_info_dict: true}`` works too.
* :class:`GoalFeaturesExtractor` -- the policy's input: the goal env's goal-free
  ``observation`` beside the features of ``Formation6DOF-v0``'s observation that depend on the
  goal (position error, error quaternion, fine position and attitude, the guidance errors of
  the reward), computed in the network from ``achieved_goal`` and ``desired_goal``, so that
  they are right for a relabelled goal too; and the desired goal itself (scaled).
"""

from __future__ import annotations

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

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

    def __init__(self, *args, copy_info_dict: bool = True, **kwargs):
        super().__init__(*args, copy_info_dict=True, **kwargs)
        self.infos = _RewardInputStore(self.buffer_size, self.n_envs)


def _canonical(q: th.Tensor) -> th.Tensor:
    return th.where(q[:, :1] < 0.0, -q, q)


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
                 clip: float = 10.0, guidance_position_gain: float = 0.04,
                 guidance_max_speed: float = 0.3, guidance_attitude_gain: float = 0.08,
                 guidance_max_rate: float = 0.03):
        obs_dim = observation_space["observation"].shape[0]
        super().__init__(observation_space, obs_dim + 32)
        self.s = dict(position_scale=position_scale, velocity_scale=velocity_scale,
                      rate_scale=rate_scale, fine_position=fine_position,
                      fine_velocity=fine_velocity, fine_angle=fine_angle, fine_rate=fine_rate,
                      clip=clip, k_p=guidance_position_gain, v_max=guidance_max_speed,
                      k_q=guidance_attitude_gain, w_max=guidance_max_rate)

    @staticmethod
    def _guidance(v, g, lim, e, en):
        gain = th.where(g * en > lim, lim / en.clamp_min(1e-12), th.full_like(en, g))
        return v + gain * e

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        s = self.s
        o, ag, dg = obs["observation"], obs["achieved_goal"], obs["desired_goal"]
        e = ag[:, :3] - dg[:, :3]
        d = e.norm(dim=1, keepdim=True)
        b, a = ag[:, 3:], dg[:, 3:] * th.tensor([1.0, -1.0, -1.0, -1.0], device=ag.device)
        a0, a1, a2, a3 = a.unbind(1)
        b0, b1, b2, b3 = b.unbind(1)
        q_e = th.stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
                        a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                        a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1,
                        a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0], dim=1)
        q_e = _canonical(q_e)
        q_e = q_e / q_e.norm(dim=1, keepdim=True).clamp_min(1e-12)
        sn = q_e[:, 1:].norm(dim=1, keepdim=True)
        theta = 2.0 * th.atan2(sn, q_e[:, :1])
        phi = q_e[:, 1:] * (theta / sn.clamp_min(1e-12))
        v, w = o[:, 0:3] * s["velocity_scale"], o[:, 3:6] * s["rate_scale"]
        gv = self._guidance(v, s["k_p"], s["v_max"], e, d)
        gw = self._guidance(w, s["k_q"], s["w_max"], phi, theta)
        c = s["clip"]
        return th.cat([
            o,
            (e / s["position_scale"]).clamp(-c, c),
            q_e,
            th.tanh(e / s["fine_position"]),
            th.tanh(phi / s["fine_angle"]),
            (gv / s["velocity_scale"]).clamp(-c, c),
            (gw / s["rate_scale"]).clamp(-c, c),
            th.tanh(gv / s["fine_velocity"]),
            th.tanh(gw / s["fine_rate"]),
            (dg[:, :3] / s["position_scale"]).clamp(-c, c),
            _canonical(dg[:, 3:]),
        ], dim=1)
