"""formation-env: 6-DOF leader-follower spacecraft formation flying, and its Gymnasium env.

Importing the package registers ``Formation6DOF-v0`` and ``FormationGoal6DOF-v0`` (the
goal-conditioned variant, :mod:`formation_env.envs.goal`) with Gymnasium (also reachable as
``gym.make("formation_env:Formation6DOF-v0")`` without a prior import). Imported by
rl-baselines3-zoo (``python -m rl_zoo3.train --gym-packages formation_env``), it also makes the
zoo's evaluation env use the recipe's ``env_kwargs`` like its training envs and lets the zoo
train the recipes' project-specific keys (:mod:`formation_env.zoo`); ``python -m
formation_env.zoo {train,enjoy,record_video} ...`` runs a zoo script with that done
(``rl_zoo3.record_video`` has no ``--gym-packages``).

``gym.make("FormationGoal6DOF-v0")`` returns the goal env itself, without Gymnasium's
``PassiveEnvChecker`` / ``OrderEnforcing`` wrappers, so that ``env.compute_reward`` works on it
(Gymnasium 1.x wrappers forward no attributes; SB3's ``check_env`` and HER docs call it there).

The package itself does not import Gymnasium: ``import formation_env.dynamics`` (the physics)
needs only numpy, scipy and numba. The registration happens at once when Gymnasium is already
imported, else the moment it is (a one-shot import hook, :class:`_RegisterWhenImported`), so
``import formation_env; import gymnasium as gym; gym.make("Formation6DOF-v0")`` works too.
"""

import importlib.abc
import importlib.util
import sys

ENV_ID = "Formation6DOF-v0"
#: The goal-conditioned variant (Gymnasium-Robotics' convention, for HER).
GOAL_ENV_ID = "FormationGoal6DOF-v0"
#: The docking task (:mod:`formation_env.dock`).
DOCK_ENV_ID = "FormationDock6DOF-v0"
#: The default time limit [steps] (2000 steps of 1 s): the default of ``task.max_episode_steps``,
#: at which the env truncates its episodes itself (the registration adds no ``TimeLimit``).
MAX_EPISODE_STEPS = 2000


def _register():
    """Register the env with Gymnasium (once)."""
    from gymnasium.envs.registration import register, registry

    if ENV_ID not in registry:
        register(
            id=ENV_ID,
            entry_point="formation_env.envs.formation:Formation6DOFEnv",
            vector_entry_point="formation_env.envs.vector:Formation6DOFVectorEnv",
        )
    if DOCK_ENV_ID not in registry:
        register(
            id=DOCK_ENV_ID,
            entry_point="formation_env.dock.envs:FormationDock6DOFEnv",
            vector_entry_point="formation_env.dock.envs:FormationDock6DOFVectorEnv",
        )
    if GOAL_ENV_ID not in registry:
        register(
            id=GOAL_ENV_ID,
            entry_point="formation_env.envs.goal:FormationGoal6DOFEnv",
            vector_entry_point="formation_env.envs.goal:FormationGoal6DOFVectorEnv",
            # gym.make returns the env itself, without Gymnasium's PassiveEnvChecker and
            # OrderEnforcing wrappers (the env checks its inputs and the reset-before-step
            # order itself): Gymnasium 1.x wrappers forward no attributes, and goal-env users
            # (SB3's check_env, HER) call env.compute_reward on what gym.make returns
            order_enforce=False,
            disable_env_checker=True,
        )


class _RegisterWhenImported(importlib.abc.MetaPathFinder):
    """Runs :func:`_register` right after ``gymnasium`` is first imported, then removes itself."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            _register()

        spec.loader.exec_module = exec_then_register
        return spec


if "gymnasium" in sys.modules:
    _register()
elif not any(isinstance(f, _RegisterWhenImported) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenImported())

if "rl_zoo3.exp_manager" in sys.modules:  # imported by rl_zoo3.train --gym-packages formation_env
    from formation_env.zoo import patch_rl_zoo3

    patch_rl_zoo3()
