# SAC hyperparameters, keyed by env id (rl-baselines3-zoo schema; see agents/hyperparams.py).
# On one CPU core SAC's wall time is its gradient steps (about 80/s here with [64, 64] nets and
# batch 1024), while the batched env makes ~50k env-steps/s. So the recipe buys data, not
# updates: 32 envs, one gradient step per 32 env steps, 8-step returns, normalised observations
# and rewards. The cubic action map gives fine torque near zero (J_z = 0.003 kg m^2: one
# full-torque step about z changes the rate by 1.9 deg/s against a 0.1 deg/s tolerance); with
# the linear map SAC held the pose but never met the rate tolerance.
# The main job stops when the agent is solved (train.py's rule: success >= 95 % in two
# consecutive 20-episode evaluations, every 50k steps) or at the step cap below, about 14 min on
# one core. Measurements: docs/results/default.md (benchmarks/learning.py).
default: &default
  policy: MlpPolicy
  n_timesteps: 100000

Formation6DOF-v0:
  <<: *default
  n_timesteps: 2000000      # the cap: ~14 min on one core (~2,400 steps/s); seeds 0-4 stopped at
                            # 0.85-1.1 M steps (docs/results/default.md)
  env_kwargs:
    actuators: {action_exponent: 3.0}   # cubic map u = limit a^3 (the env's default is linear)
    reward: {guidance_max_speed: 0.2}   # guidance field v_c = -sat(0.04 e_p, 0.2 m/s) (env: 0.3):
                                        # a slower transfer and a later arrival cost less fuel
    observation: {guidance_features: true}  # observe v - v_c and w_r - w_c, the errors the
        # reward's velocity and rate terms price. Without them the policy had to rebuild v_c
        # from e_p through the saturation: runs sat 15-30 m off the target for up to 1 M steps
        # (attitude long solved) and stopped at 1.4-1.65 M steps, one seed of five failed at
        # 2.2 M; with them all five stopped at 0.85-1.1 M.
  n_envs: 32                # env data is cheap (batched core) ...
  normalize: {norm_obs: true, norm_reward: true}
  learning_rate: 1.0e-3
  buffer_size: 500000
  learning_starts: 20000
  batch_size: 1024          # ... and a larger batch costs little per gradient step
  tau: 0.01
  gamma: 0.98
  n_steps: 8                # 8-step returns: the actuators need tens of steps to show effect
  train_freq: 1             # one gradient step per vector step of 32 env steps
  gradient_steps: 1
  ent_coef: auto_0.1        # start the entropy weight at 0.1, not 1: exploration noise on the
                            # z torque (J_z = 0.003 kg m^2) costs reward at every step
  policy_kwargs:
    net_arch: [64, 64]

# Several followers (formation_env.multi): one SAC policy shared by the followers, one SB3 row per
# follower, 11 formations of 3 = 33 rows (the default block's 32 envs); the default block's
# settings plus the crossing geometry and a 5x separation term. Measured (seeds 0-2, 3 M steps
# each, 100 held-out crossing episodes, benchmarks/multi_pd.py --run): 48 %, 67 %, 18 % success
# (every follower, no collision), 8 %, 6 %, 4 % collisions: not reliable (docs/multi.md). The
# positions converge by ~1.5 M steps; the attitude (1-2 deg at 2 M) is what stays short.
# The reliable recipe is PPO's (configs/ppo.yml: the reward's avoidance field and target_kl);
# SAC with the avoidance field has not been run.
FormationMulti6DOF-v0:
  <<: *default
  n_timesteps: 3000000
  env_kwargs:
    formation: crossing
    separation_weight: 5.0
    actuators: {action_exponent: 3.0}
    reward: {guidance_max_speed: 0.2}
    observation: {guidance_features: true}
  n_envs: 11
  normalize: {norm_obs: true, norm_reward: true}
  learning_rate: 1.0e-3
  buffer_size: 500000
  learning_starts: 20000
  batch_size: 1024
  tau: 0.01
  gamma: 0.98
  n_steps: 8
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto_0.1
  policy_kwargs:
    net_arch: [64, 64]

Pendulum-v1:
  <<: *default
  n_timesteps: 20000
  learning_rate: 1.0e-3
  policy_kwargs:
    net_arch: [64, 64]

# SAC + HER on the goal-conditioned env: a target drawn each episode (20-200 m shell around the
# leader, any attitude). HER relabels stored transitions with poses reached later in the same
# episode ("future", 1 per real one) and recomputes their reward with the env's compute_reward
# (the env's own reward for that goal). The policy's GoalFeaturesExtractor rebuilds, in the
# network, the goal-dependent features of Formation6DOF-v0's observation from the two goals (so
# they are right for relabelled goals). Otherwise the Formation6DOF-v0 recipe: 8-step returns
# (FormationHerReplayBuffer's, under each sample's goal), normalised rewards, the 0.2 m/s field.
# Measured (docs/results/goal-conditioned.md; benchmarks/learning.py --env
# FormationGoal6DOF-v0 --algos sac --seeds 0 1 2, 100 unseen targets, busy 2-core machine):
# 100 %, 100 %, 100 % (best = final models), stopped solved at 0.80 / 0.80 / 1.35 M steps,
# 11 / 11 / 18 min; delta-v 0.71x PD+'s. Before (no n-step returns, raw rewards, the 0.3 m/s
# field, 4 goals per transition): 0 % after 2.57 M steps, the policy flew away from its goals.
# With 4 goals per transition and the rest as now: 86 / 99 / 100 % (seed 0 stopped at 0.6 M
# steps on two 20-episode evaluations at 95 %; its failures held the attitude 0.9-1.9 deg off):
# hence 1 goal (seed 0: 100 %, same steps, 25 % faster per step) and 50 evaluation episodes.
FormationGoal6DOF-v0:
  <<: *default
  policy: MultiInputPolicy
  n_timesteps: 4000000      # the cap: under an hour on one core (~1,200-1,700 steps/s); the
                            # benchmark's seeds stopped solved at 0.8-1.35 M steps
  env_kwargs:
    actuators: {action_exponent: 3.0}   # the cubic map, as for Formation6DOF-v0
    reward: {guidance_max_speed: 0.2}   # as Formation6DOF-v0 (the extractor's kwargs below too)
  n_envs: 32                # as Formation6DOF-v0: a gradient step costs ~17 ms (CPU), an env
                            # step ~0.005 ms (batched): twice the data for ~5 % more time
  normalize: {norm_obs: false, norm_reward: true}  # the extractor reads the goals in metres
  replay_buffer_class: FormationHerReplayBuffer  # HerReplayBuffer keeping only the reward inputs
  replay_buffer_kwargs: {n_sampled_goal: 1, goal_selection_strategy: future}
  n_steps: 8                # 8-step returns under the sample's goal (FormationHerReplayBuffer)
  learning_rate: 1.0e-3
  eval_episodes: 50         # train.py's evaluations (the stopping rule): 50 targets, not 20
  buffer_size: 500000       # about 680 bytes a transition (float64 goals, reward inputs)
  learning_starts: 70000    # HER samples only after one episode has ended: 32 x 2000 steps
  batch_size: 1024
  tau: 0.01
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto_0.1
  policy_kwargs:
    net_arch: [64, 64]
    features_extractor_class: GoalFeaturesExtractor
    features_extractor_kwargs: {guidance_max_speed: 0.2}  # the env's reward.guidance_max_speed
    share_features_extractor: true  # one extractor module for the actor and the critic (it has
        # no parameters): its memo serves the critic the actor's features (3 of the 5 calls of
        # a gradient step computed, not 5)

# Docking (formation_env.dock): the held target by default; a tumbling target with
# --env-kwargs "docking:{target_attitude: tumbling}". The cubic action map gives fine thrust near
# the port (the contact gate is 1-5 cm/s, 5 cm); 32 batched envs as Formation6DOF-v0's recipe.
FormationDock6DOF-v0:
  <<: *default
  n_timesteps: 3000000      # the cap
  env_kwargs:
    scenario: {actuators: {action_exponent: 3.0}}
  n_envs: 32
  normalize: {norm_obs: true, norm_reward: true}
  learning_rate: 1.0e-3
  buffer_size: 500000
  learning_starts: 20000
  batch_size: 1024
  tau: 0.01
  gamma: 0.99               # docking pays at the end of a 400-900 s approach
  n_steps: 8
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto_0.1
  policy_kwargs:
    net_arch: [128, 128]
