"""formation-env: 6-DOF leader-follower spacecraft formation flying, and its Gymnasium env.

Importing the package registers ``Formation6DOF-v0`` (also reachable as
``gym.make("formation_env:Formation6DOF-v0")`` without a prior import). Imported by
rl-baselines3-zoo (``python -m rl_zoo3.train --gym-packages formation_env``), it also makes the
zoo's evaluation env use the recipe's ``env_kwargs`` like its training envs
(:mod:`formation_env.zoo`).
"""

import sys

from gymnasium.envs.registration import register, registry

ENV_ID = "Formation6DOF-v0"
#: The default time limit [steps] (2000 steps of 1 s): the default of ``task.max_episode_steps``,
#: at which the env truncates its episodes itself (the registration adds no ``TimeLimit``).
MAX_EPISODE_STEPS = 2000

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="formation_env.envs.formation:Formation6DOFEnv",
        vector_entry_point="formation_env.envs.vector:Formation6DOFVectorEnv",
    )

if "rl_zoo3.exp_manager" in sys.modules:  # imported by rl_zoo3.train --gym-packages formation_env
    from formation_env.zoo import patch_rl_zoo3

    patch_rl_zoo3()
