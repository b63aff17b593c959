"""Agents for the formation-flying environment: learned (Stable-Baselines3) and model-based.

``ALGOS`` maps the ``--algo`` names of ``train.py`` to the SB3 / sb3-contrib classes;
``CONTROLLERS`` maps controller names to the model-based baselines of
:mod:`agents.controllers`, which share SB3's ``predict`` signature so that one evaluation
(:mod:`agents.evaluate`) serves both.
"""

from __future__ import annotations

from sb3_contrib import TQC
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3

from agents.controllers import PDPlusController, SlidingSurfaceController

ALGOS = {"a2c": A2C, "ddpg": DDPG, "ppo": PPO, "sac": SAC, "td3": TD3, "tqc": TQC}
OFF_POLICY = ("ddpg", "sac", "td3", "tqc")
CONTROLLERS = {"pd": PDPlusController, "smc": SlidingSurfaceController}

__all__ = ["ALGOS", "CONTROLLERS", "OFF_POLICY", "PDPlusController", "SlidingSurfaceController"]
