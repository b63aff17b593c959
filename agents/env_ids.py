"""The env ids the agents know and the tests on them: plain strings, no Gymnasium, SB3 or
formation_env import, so that every module of ``agents`` (and the CLIs' ``--help``) can use them.
:mod:`agents.envs` and :mod:`agents.multi` re-export them."""

from __future__ import annotations

DEFAULT_ENV = "Formation6DOF-v0"
VEC_ENVS = ("auto", "dummy", "subproc", "batched")

#: The goal-conditioned env (SAC + HER): ``HerReplayBuffer`` calls its
#: ``env_method("compute_reward", ...)`` (the batched ``FormationGoalSB3VecEnv`` and
#: ``DummyVecEnv`` over ``gym.make`` copies both answer it).
GOAL_ENV_ID = "FormationGoal6DOF-v0"

#: The id of several followers (:mod:`agents.multi`; not a Gymnasium registration).
MULTI_ENV_ID = "FormationMulti6DOF-v0"


#: The docking task (``formation_env.dock``; its own batched SB3 VecEnv).
DOCK_ENV_ID = "FormationDock6DOF-v0"


def is_dock(env_id: str) -> bool:
    """Whether ``env_id`` names FormationDock6DOF (with or without a ``module:`` prefix)."""
    return env_id.split(":")[-1] == DOCK_ENV_ID


#: The controllers (``agents.CONTROLLERS`` names) that fly the docking task; the others fly the
#: formation envs.
DOCK_CONTROLLERS = ("dock", "dock_mpc")


def controllers_for(env_id: str, names) -> list[str]:
    """The names among ``names`` (``agents.CONTROLLERS`` keys) of the controllers that fly
    ``env_id``: the docking controllers for FormationDock6DOF, the others for the rest."""
    dock = is_dock(env_id)
    return [n for n in names if (n in DOCK_CONTROLLERS) == dock]


def is_formation(env_id: str) -> bool:
    return env_id.split(":")[-1].startswith("Formation")


def is_goal(env_id: str) -> bool:
    """Whether ``env_id`` names FormationGoal6DOF (with or without a ``module:`` prefix)."""
    return env_id.split(":")[-1] == GOAL_ENV_ID


def is_multi(env_id: str) -> bool:
    """Whether ``env_id`` names FormationMulti6DOF (with or without a ``module:`` prefix)."""
    return env_id.split(":")[-1] == MULTI_ENV_ID
