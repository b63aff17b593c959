"""Residual RL: the agent's action is a correction to a model-based controller's command.

``action = clip(controller(state) + scale * a, -1, 1)`` with the agent's action ``a`` in
[-1, 1], which the env then maps by its ``action_exponent`` (the controller's command is in the
map's coordinates, so under the cubic map a correction moves a small command by little): with
``a = 0`` the env is flown by the controller (PD+ by default, 100 % success on the
default task), and the agent learns what to add. Enable it in a config block or on the command
line (``-params residual:"{controller: pd, scale: 0.2}"``); the run's ``args.yml`` records it and
evaluation rebuilds the same env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

RESIDUAL_KEYS = ("controller", "scale")


def check_residual(spec: Any, source: str = "residual") -> dict | None:
    """The validated ``{controller, scale}`` mapping (None: no residual), or ValueError."""
    from agents import CONTROLLERS

    if spec is None or spec is False:
        return None
    if spec is True:
        spec = {}
    if not isinstance(spec, dict):
        raise ValueError(f"{source} must be a mapping {{controller, scale}}, got {spec!r}")
    unknown = set(spec) - set(RESIDUAL_KEYS)
    if unknown:
        raise ValueError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: {RESIDUAL_KEYS}")
    out = {"controller": spec.get("controller", "pd"), "scale": spec.get("scale", 0.2)}
    if out["controller"] not in CONTROLLERS:
        raise ValueError(f"{source}.controller must be one of {sorted(CONTROLLERS)}, "
                         f"got {out['controller']!r}")
    scale = out["scale"]
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0.0 < scale <= 2.0:
        raise ValueError(f"{source}.scale must be a number in (0, 2], got {scale!r}")
    out["scale"] = float(scale)
    return out


class ResidualVecEnv(VecEnvWrapper):
    """A VecEnv whose actions are corrections to a controller's (see the module docstring).

    ``venv`` is the raw formation VecEnv (batched, dummy or subproc): the controller reads the
    physical state from it before each step (its ``plant``; with ``subproc``, one ``get_attr``
    round trip per step: correct, slower than ``batched``).
    """

    def __init__(self, venv: VecEnv, controller: str = "pd", scale: float = 0.2):
        from agents import CONTROLLERS

        spec = check_residual({"controller": controller, "scale": scale})
        super().__init__(venv)
        self.controller = CONTROLLERS[spec["controller"]](venv)
        self.scale = spec["scale"]

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 6):
            raise ValueError(f"action must have shape ({self.num_envs}, 6), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        base, _ = self.controller.predict(None)
        applied = np.clip(base + self.scale * np.clip(a, -1.0, 1.0), -1.0, 1.0)
        self.venv.step_async(applied.astype(np.float32))

    def step_wait(self):
        return self.venv.step_wait()

    def reset(self):
        return self.venv.reset()


class ResidualPolicy:
    """A trained residual agent and its controller as one SB3-style policy on a single env
    (for playing an episode outside the vector env, e.g. render frames)."""

    def __init__(self, model, env, controller: str = "pd", scale: float = 0.2):
        from agents import CONTROLLERS

        spec = check_residual({"controller": controller, "scale": scale})
        self.model, self.scale = model, spec["scale"]
        self.controller = CONTROLLERS[spec["controller"]](env)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        a, state = self.model.predict(observation, state, episode_start, deterministic)
        base, _ = self.controller.predict(observation)
        applied = np.clip(base + self.scale * np.clip(a, -1.0, 1.0), -1.0, 1.0)
        return applied.astype(np.float32), state
