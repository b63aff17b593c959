# PPO: 16 batched envs in one process, observation and return normalisation, gamma 0.97,
# n_steps 256 x 16 envs per update, batch 512, 10 epochs, lr 3e-4, initial log-std -0.5 (the
# recipe that learned a prototype of this task in 6-8 minutes). The run stops when solved
# (train.py's rule: success >= 95 % in two consecutive 20-episode evaluations) or at the cap.
# Measurements: docs/results/default.md (benchmarks/learning.py).
default: &default
  policy: MlpPolicy
  n_timesteps: 1000000

Formation6DOF-v0:
  <<: *default
  n_timesteps: 2000000      # the cap: ~5 min on one core (~7,000 env-steps/s)
  env_kwargs:
    observation: {guidance_features: true}  # observe v - v_c and w_r - w_c (see sac.yml)
    reward: {guidance_max_speed: 0.2}       # v_c = -sat(0.04 e_p, 0.2 m/s) (env: 0.3): less fuel
  # Before the guidance features, the env's observation and reward: 100 % on 5 of 5 seeds at
  # delta-v 1.23x PD+'s; the slower field alone (0.15 m/s) held seed 0 25-30 m off the target
  # at 1.1 M steps, and fuel weights of 0.1-0.2 (env: 0.05) failed single seeds.
  n_envs: 16
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.97
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    net_arch: {pi: [64, 64], vf: [64, 64]}

# The realistic scenario (configs/envs/realistic.yml: navigation noise, bias and delay, on-off
# thrusters with magnitude and alignment errors, torque noise, a dispersed follower;
# `train.py --algo ppo --env-kwargs scenario:realistic` takes this block): the default block plus
# SAC's cubic action map u = limit a^3. With the linear map the policy chased the navigation
# noise (seed 0: 95 % on 100 held-out episodes at 2.83 m/s, 1.35x PD+'s 2.09); with the cubic
# one small, noise-driven actions give tiny forces (seed 0: 94 % at 1.05 m/s). Measured over
# seeds: docs/results/realistic.md.
Formation6DOF-v0@realistic:
  <<: *default
  n_timesteps: 2000000
  env_kwargs:
    actuators: {action_exponent: 3.0}
    observation: {guidance_features: true}
    reward: {guidance_max_speed: 0.2}
  n_envs: 16
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.97
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    net_arch: {pi: [64, 64], vf: [64, 64]}

# The fuel scenario (configs/envs/fuel.yml; `train.py --algo ppo --env-kwargs scenario:fuel`
# takes this block instead of the one above, whose env_kwargs tune the default task). Its
# observation and reward are the scenario's own (guidance errors and time to go observed; -100
# per m/s of delta-v, +1 per step held from 1700 s on). Same network and update as above, but a
# longer discount: the hold bonus comes at the end of a 1700 s transfer, and gamma 0.995
# (horizon ~200 s) matches the scenario's terminal_gamma. Untuned: the smoke run (100 k steps)
# only shows that it trains.
Formation6DOF-v0@fuel:
  <<: *default
  n_timesteps: 5000000      # the cap: ~12 min on one core
  n_envs: 16
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    net_arch: {pi: [64, 64], vf: [64, 64]}

# Several followers (formation_env.multi; pip install -e ".[multi]" for the PettingZoo env, not
# needed here): parameter-shared PPO over one SB3 row per follower, n_envs formations of 3.
# The crossing reconfiguration, where uncoordinated PD+ collides in every episode. The single
# env's block with the crossing geometry, plus:
# - a roundabout avoidance field in the reward's guidance (avoidance_speed 0.3 m/s within
#   avoidance_radius 25 m; the velocity term prices v - v_c - v_a, and that error is observed):
#   the reward tells each follower how to give way. Of the 13 earlier runs evaluated on the
#   held-out episodes (PPO and SAC without the field, with an agent indicator, separation
#   weights 1-5, a weaker field, the field observed apart from the guidance error), 2 had no
#   collision; the others collided in 4-47 % of the episodes, passing each other at a median
#   2-7 m (docs/multi.md);
# - target_kl 0.02: without it the updates of late training grew to approx_kl 0.06 (clip
#   fraction 0.34) and one seed's evaluations fell from 80 % to 0-40 %.
# Measured (seeds 0-2, 100 held-out crossing episodes each, benchmarks/multi_pd.py --run): 100 %
# success and no collision on every seed, stopped solved at 0.8-1.1 M steps (200-244 s).
FormationMulti6DOF-v0:
  <<: *default
  n_timesteps: 3000000
  env_kwargs:
    formation: crossing
    avoidance_speed: 0.3
    avoidance_radius: 25.0
    observation: {guidance_features: true}
    reward: {guidance_max_speed: 0.2}
  n_envs: 8                 # 8 formations x 3 followers = 24 rows
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.97
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  target_kl: 0.02
  policy_kwargs:
    log_std_init: -0.5
    net_arch: {pi: [64, 64], vf: [64, 64]}

# The goal-conditioned env without HER (PPO is on-policy: no relabelling): a target drawn each
# episode, the default block's update with the goal features computed in the network
# (agents.goal.GoalFeaturesExtractor, as SAC + HER's recipe in sac.yml) and the returns
# normalised (not the observation: the extractor reads the goals in metres). Measured
# (benchmarks/learning.py --env FormationGoal6DOF-v0 --algos ppo --seeds 0 1 2, 100 unseen
# targets): 100 / 97 / 100 %, stopped solved at 0.95 / 0.6 / 0.7 M steps (under 3 min each),
# delta-v 0.75-0.80x PD+'s (docs/results/goal-conditioned.md).
FormationGoal6DOF-v0:
  <<: *default
  policy: MultiInputPolicy
  n_timesteps: 10000000     # the cap
  env_kwargs:
    reward: {guidance_max_speed: 0.2}
  n_envs: 16
  eval_episodes: 50         # train.py's evaluations (the stopping rule), as in sac.yml's block
  normalize: {norm_obs: false, norm_reward: true}
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.97
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    net_arch: {pi: [64, 64], vf: [64, 64]}
    features_extractor_class: GoalFeaturesExtractor
    features_extractor_kwargs: {guidance_max_speed: 0.2}  # the env's reward.guidance_max_speed
