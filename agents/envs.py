"""Building the vectorised environments the trainer and the evaluation use.

Three kinds (``--vec-env``):

* ``dummy``: SB3's ``DummyVecEnv`` over ``gym.make(env_id)`` copies (any Gymnasium env);
* ``subproc``: SB3's ``SubprocVecEnv``, one process per env (only worth it for slow envs; on a
  one- or two-core machine it is slower than ``dummy``);
* ``batched``: ``formation_env.envs.sb3.FormationSB3VecEnv`` (``FormationGoalSB3VecEnv`` for
  ``FormationGoal6DOF-v0``: its ``env_method("compute_reward", ...)`` is what HER calls;
  ``formation_env.dock.envs.FormationDockSB3VecEnv`` for ``FormationDock6DOF-v0``), the SB3
  VecEnv over the batched physics core (one numba call steps all envs); Formation envs only;
* ``auto`` (the default): ``batched`` for Formation env ids, ``dummy`` otherwise.

Every training env is wrapped in :class:`EpisodeMonitor` (SB3's ``VecMonitor`` writing the
Monitor CSV with the episode's success and final errors), then optionally ``VecNormalize``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    SubprocVecEnv,
    VecEnv,
    VecMonitor,
    VecNormalize,
)

from agents.env_ids import (  # noqa: F401  (re-exported)
    DEFAULT_ENV,
    DOCK_ENV_ID,
    GOAL_ENV_ID,
    MULTI_ENV_ID,
    VEC_ENVS,
    is_dock,
    is_formation,
    is_goal,
    is_multi,
)

#: info keys written to the Monitor CSV at episode end when the env provides them.
EPISODE_INFO_KEYS = ("is_success", "position_error", "attitude_error", "delta_v")
#: and, for FormationDock6DOF-v0, the shield's interventions (position_error: the port range).
DOCK_EPISODE_INFO_KEYS = (*EPISODE_INFO_KEYS, "shield_interventions")
#: and, for FormationMulti6DOF-v0, the formation's outcome.
MULTI_EPISODE_INFO_KEYS = (*EPISODE_INFO_KEYS, "formation_success", "follower_collision")


def import_env_package(env_id: str) -> None:
    """Import the package that registers ``env_id`` (``formation_env`` for Formation ids)."""
    if env_id.startswith("Formation") or ":" not in env_id:
        try:
            import formation_env  # noqa: F401  (registers Formation6DOF-v0)
        except ImportError:
            if env_id.startswith("Formation"):
                raise


def resolve_vec_env(vec_env: str, env_id: str) -> str:
    if vec_env not in VEC_ENVS:
        raise ValueError(f"--vec-env must be one of {VEC_ENVS}, got {vec_env!r}")
    if vec_env == "auto":
        return "batched" if is_formation(env_id) and batched_available() else "dummy"
    if vec_env == "batched" and not is_formation(env_id):
        raise ValueError(f"--vec-env batched needs a Formation env, got {env_id!r}")
    return vec_env


def batched_available() -> bool:
    try:
        from formation_env.envs.sb3 import FormationSB3VecEnv  # noqa: F401
    except ImportError:
        return False
    return True


class EpisodeMonitor(VecMonitor):
    """SB3's ``VecMonitor`` that records the :data:`EPISODE_INFO_KEYS` an env provides (NaN where
    an info lacks a key, so any env can be monitored)."""

    def __init__(self, venv: VecEnv, filename: str | None = None, info_keywords=EPISODE_INFO_KEYS):
        super().__init__(venv, filename, tuple(info_keywords))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.episode_returns += rewards
        self.episode_lengths += 1
        new_infos = list(infos)
        for i in np.flatnonzero(dones):
            info = dict(infos[i])
            episode_info = {
                "r": float(self.episode_returns[i]),
                "l": int(self.episode_lengths[i]),
                "t": round(time.time() - self.t_start, 6),
            }
            for key in self.info_keywords:
                value = info.get(key, np.nan)
                episode_info[key] = float(value) if np.ndim(value) == 0 else np.nan
            info["episode"] = episode_info
            self.episode_count += 1
            self.episode_returns[i] = 0
            self.episode_lengths[i] = 0
            if self.results_writer:
                self.results_writer.write_row(episode_info)
            new_infos[i] = info
        return obs, rewards, dones, new_infos


def time_limit_in_task(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with an int ``max_episode_steps`` moved into ``task.max_episode_steps`` for
    Formation envs (other envs' kwargs as they are): the env's own time limit, which every
    adapter and its ``plant`` report, where ``gym.make`` would add a ``TimeLimit`` wrapper that
    only the outermost ``spec`` shows (and that cannot lengthen an episode past the task's)."""
    kwargs = dict(env_kwargs)
    section = "docking" if is_dock(env_id) else "task"
    limit, task = kwargs.get("max_episode_steps"), kwargs.get(section)
    if (is_formation(env_id) and isinstance(limit, int) and not isinstance(limit, bool)
            and (task is None or isinstance(task, Mapping))):
        del kwargs["max_episode_steps"]
        kwargs[section] = {**(task or {}), "max_episode_steps": limit}
    return kwargs


def _make_thunk(env_id: str, env_kwargs: dict[str, Any], render_mode=None, worker=False):
    def thunk():
        if worker:  # a SubprocVecEnv worker: Ctrl-C and a closed terminal (SIGHUP) reach the
            import signal  # whole process group, and the trainer stops the run itself (its

            # workers must live until then; they end with the trainer's pipe)
            for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                signal.signal(signum, signal.SIG_IGN)
        import_env_package(env_id)
        kwargs = dict(env_kwargs)
        if render_mode is not None:
            kwargs["render_mode"] = render_mode
        return gym.make(env_id, **kwargs)

    return thunk


def make_raw_venv(
    env_id: str,
    n_envs: int = 1,
    vec_env: str = "auto",
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> VecEnv:
    """``n_envs`` copies of ``env_id`` as an SB3 VecEnv of kind ``vec_env``, seeded, unwrapped.
    ``FormationMulti6DOF-v0``: ``n_envs`` formations, one VecEnv row per follower (parameter
    sharing; :mod:`agents.multi`), whatever ``vec_env`` says."""
    if is_multi(env_id):
        from agents.multi import make_multi_venv

        return make_multi_venv(n_envs, seed, env_kwargs)
    import_env_package(env_id)
    env_kwargs = time_limit_in_task(env_id, env_kwargs or {})
    kind = resolve_vec_env(vec_env, env_id)
    if kind == "batched" and is_dock(env_id):
        from formation_env.dock.envs import FormationDockSB3VecEnv

        venv = FormationDockSB3VecEnv(n_envs, seed=seed, **env_kwargs)
    elif kind == "batched":
        from formation_env.envs.sb3 import FormationGoalSB3VecEnv, FormationSB3VecEnv

        cls = FormationGoalSB3VecEnv if is_goal(env_id) else FormationSB3VecEnv
        venv = cls(n_envs, seed=seed, **env_kwargs)
    else:
        thunks = [_make_thunk(env_id, env_kwargs, worker=kind == "subproc") for _ in range(n_envs)]
        venv = SubprocVecEnv(thunks) if kind == "subproc" else DummyVecEnv(thunks)
        if seed is not None:
            venv.seed(seed)
    return venv


def make_venv(
    env_id: str,
    n_envs: int = 1,
    vec_env: str = "auto",
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    monitor_file: Path | str | None = None,
    normalize: dict | None = None,
    normalize_path: Path | str | None = None,
    training: bool = True,
    residual: dict | None = None,
) -> VecEnv:
    """The training (or evaluation) env: raw venv -> [residual] -> :class:`EpisodeMonitor` ->
    VecNormalize.

    ``residual`` (``{controller, scale}``, see :mod:`agents.residual`) makes the action a
    correction to a model-based controller's.

    ``normalize`` is a dict of VecNormalize kwargs (None: no normalisation); with
    ``normalize_path`` the statistics are loaded from that file. For evaluation
    (``training=False``) the statistics are frozen and rewards are left raw.
    """
    venv = make_raw_venv(env_id, n_envs, vec_env, seed, env_kwargs)
    if residual:
        from agents.residual import ResidualVecEnv

        venv = ResidualVecEnv(venv, **residual)
    keys = (MULTI_EPISODE_INFO_KEYS if is_multi(env_id) else DOCK_EPISODE_INFO_KEYS
            if is_dock(env_id) else EPISODE_INFO_KEYS)
    venv = EpisodeMonitor(venv, str(monitor_file) if monitor_file else None, keys)
    if normalize is not None or normalize_path is not None:
        if normalize_path is not None and Path(normalize_path).is_file():
            venv = VecNormalize.load(str(normalize_path), venv)
        else:
            kwargs = {"gamma": 0.99, **(normalize or {})}
            venv = VecNormalize(venv, **kwargs)
        if not training:
            venv.training = False
            venv.norm_reward = False
    return venv


@contextmanager
def quiet_load():
    """Loading a model saved with ``n_steps > 1``: SB3 warns that ``n_steps`` "is ignored"
    because the saved ``replay_buffer_class`` is ``NStepReplayBuffer`` -- but the saved
    ``replay_buffer_kwargs`` carry ``n_steps`` and ``gamma``, so n-step returns are kept."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"`n_steps=\d+` is ignored because a custom")
        yield


def find_vecnormalize(venv: VecEnv) -> VecNormalize | None:
    """The VecNormalize layer of a wrapped VecEnv, or None."""
    while venv is not None:
        if isinstance(venv, VecNormalize):
            return venv
        venv = getattr(venv, "venv", None)
    return None
