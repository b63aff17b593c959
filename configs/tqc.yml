# TQC (sb3-contrib): SAC with a distributional critic; same budget logic as configs/sac.yml,
# about 30 % slower per gradient step (25 quantiles x 2 critics).
default: &default
  policy: MlpPolicy
  n_timesteps: 100000

Formation6DOF-v0:
  <<: *default
  # the recipe of configs/sac.yml (data, not updates, the cubic action map); not tuned or
  # measured for tqc itself
  env_kwargs:                           # configs/sac.yml's env settings, all three
    actuators: {action_exponent: 3.0}
    reward: {guidance_max_speed: 0.2}
    observation: {guidance_features: true}
  n_timesteps: 1000000
  n_envs: 32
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
  top_quantiles_to_drop_per_net: 2
  policy_kwargs:
    net_arch: [64, 64]
    n_quantiles: 25
    n_critics: 2
