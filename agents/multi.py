"""Training support for FormationMulti6DOF-v0 (issue 14): parameter-shared PPO / SAC over
:class:`formation_env.multi.vec.FormationMultiVecEnv`, one SB3 row per follower.

``make_multi_venv`` is the make function a training script needs for the id
:data:`MULTI_ENV_ID` (``FormationMulti6DOF-v0`` is not a Gymnasium registration: a formation is
a multi-agent env, reached through PettingZoo or this VecEnv).
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.vec_env import VecEnv

from agents.env_ids import MULTI_ENV_ID, is_multi  # noqa: F401  (re-exported)
from formation_env.multi.vec import FormationMultiVecEnv


def make_multi_venv(n_envs: int = 1, seed: int | None = None,
                    env_kwargs: dict[str, Any] | None = None) -> VecEnv:
    """``n_envs`` formations (``n_envs * n_followers`` rows: every follower is one env of the
    VecEnv, all acted on by the one shared policy), formation g seeded with seed + g;
    ``env_kwargs`` as :func:`formation_env.multi.parallel_env` (``formation``,
    ``n_followers``, ..., and the single env's ``scenario`` and overrides)."""
    return FormationMultiVecEnv(n_envs, seed=seed, **(env_kwargs or {}))
