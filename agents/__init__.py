"""Agents for the formation-flying environment: learned (Stable-Baselines3) and model-based.

``ALGOS`` maps the ``--algo`` names of ``train.py`` to the SB3 / sb3-contrib classes;
``CONTROLLERS`` maps controller names to the model-based baselines of
:mod:`agents.controllers` and :mod:`agents.mpc` (the MPC needs the ``opt`` extra, and is
imported only when used), which share SB3's ``predict`` signature so that one evaluation
(:mod:`agents.evaluate`) serves both.
"""

from __future__ import annotations

from sb3_contrib import TQC
from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3

from agents.controllers import PDPlusController, SlidingSurfaceController


class _Lazy:
    """A controller class imported on first use: ``agents.mpc`` needs the optional ``opt``
    extra (cvxpy, clarabel), which the default install does not have."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name

    def load(self):
        import importlib

        return getattr(importlib.import_module(self.module), self.name)

    def __call__(self, *args, **kwargs):
        return self.load()(*args, **kwargs)

    def __repr__(self):
        return f"<lazy {self.module}.{self.name}>"


ALGOS = {"a2c": A2C, "ddpg": DDPG, "ppo": PPO, "sac": SAC, "td3": TD3, "tqc": TQC}
OFF_POLICY = ("ddpg", "sac", "td3", "tqc")
#: ``mpc`` (:class:`agents.mpc.MPCController`) needs ``pip install -e ".[opt]"``.
CONTROLLERS = {"pd": PDPlusController, "smc": SlidingSurfaceController,
               "mpc": _Lazy("agents.mpc", "MPCController")}

__all__ = ["ALGOS", "CONTROLLERS", "OFF_POLICY", "PDPlusController", "SlidingSurfaceController"]
