"""formation-env: 6-DOF leader-follower spacecraft formation flying, and its Gymnasium env.

Importing the package registers ``Formation6DOF-v0`` (also reachable as
``gym.make("formation_env:Formation6DOF-v0")`` without a prior import).
"""

from gymnasium.envs.registration import register, registry

ENV_ID = "Formation6DOF-v0"
#: The registered time limit [steps] (2000 steps of 1 s).
MAX_EPISODE_STEPS = 2000

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="formation_env.envs.formation:Formation6DOFEnv",
        vector_entry_point="formation_env.envs.vector:Formation6DOFVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
