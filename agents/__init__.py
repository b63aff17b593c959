"""Agents for the formation-flying environment: learned (Stable-Baselines3) and model-based.

``ALGOS`` maps the ``--algo`` names of ``train.py`` to the SB3 / sb3-contrib classes;
``CONTROLLERS`` maps controller names to the model-based baselines of
:mod:`agents.controllers` and :mod:`agents.mpc` (the MPC needs the ``opt`` extra, and is
imported only when used), which share SB3's ``predict`` signature so that one evaluation
(:mod:`agents.evaluate`) serves both.

Importing ``agents`` imports neither torch, SB3 nor the controllers (gymnasium, scipy, numba):
``ALGOS`` and the controller classes load on first use, so that ``train.py --help`` and
``formation-evaluate --help`` answer at once.
"""

from __future__ import annotations


class _Lazy:
    """A controller class imported on first use (``agents.mpc`` also needs the optional
    ``opt`` extra, cvxpy and clarabel, which the default install does not have)."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name

    def load(self):
        import importlib

        return getattr(importlib.import_module(self.module), self.name)

    def __call__(self, *args, **kwargs):
        return self.load()(*args, **kwargs)

    def __repr__(self):
        return f"<lazy {self.module}.{self.name}>"


OFF_POLICY = ("ddpg", "sac", "td3", "tqc")
#: ``mpc`` (:class:`agents.mpc.MPCController`) needs the opt extra
#: (``pip install "formation-env[opt]"``; in a checkout ``pip install -e ".[opt]"``).
CONTROLLERS = {"pd": _Lazy("agents.controllers", "PDPlusController"),
               "smc": _Lazy("agents.controllers", "SlidingSurfaceController"),
               "mpc": _Lazy("agents.mpc", "MPCController"),
               "dock": _Lazy("agents.dock_controllers", "DockingController"),
               "dock_mpc": _Lazy("agents.dock_mpc", "DockMPC")}


def __getattr__(name: str):
    """``ALGOS`` and the controller classes, imported on first use."""
    if name == "ALGOS":
        from sb3_contrib import TQC
        from stable_baselines3 import A2C, DDPG, PPO, SAC, TD3

        algos = {"a2c": A2C, "ddpg": DDPG, "ppo": PPO, "sac": SAC, "td3": TD3, "tqc": TQC}
        globals()["ALGOS"] = algos
        return algos
    if name in ("PDPlusController", "SlidingSurfaceController"):
        from agents import controllers

        return getattr(controllers, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["ALGOS", "CONTROLLERS", "OFF_POLICY", "PDPlusController", "SlidingSurfaceController"]
