"""Gymnasium and Stable-Baselines3 adapters of the functional core (:mod:`formation_env.core`).

* :class:`~formation_env.envs.formation.Formation6DOFEnv` -- ``gym.make("Formation6DOF-v0")``;
* :class:`~formation_env.envs.vector.Formation6DOFVectorEnv` -- its ``vector_entry_point``;
* :class:`~formation_env.envs.goal.FormationGoal6DOFEnv` and
  :class:`~formation_env.envs.goal.FormationGoal6DOFVectorEnv` --
  ``gym.make("FormationGoal6DOF-v0")``, the goal-conditioned variant, and its vector env;
* :class:`~formation_env.envs.sb3.FormationSB3VecEnv` and
  :class:`~formation_env.envs.sb3.FormationGoalSB3VecEnv` -- SB3 ``VecEnv`` s of both (import
  ``formation_env.envs.sb3``; it imports stable-baselines3).
"""

from formation_env.envs.formation import Formation6DOFEnv
from formation_env.envs.goal import FormationGoal6DOFEnv, FormationGoal6DOFVectorEnv
from formation_env.envs.vector import Formation6DOFVectorEnv

__all__ = ["Formation6DOFEnv", "Formation6DOFVectorEnv", "FormationGoal6DOFEnv",
           "FormationGoal6DOFVectorEnv"]
