# DDPG: deterministic actor, one critic, Gaussian exploration noise (settings as td3.yml).
default: &default
  policy: MlpPolicy
  n_timesteps: 100000
  noise_type: normal
  noise_std: 0.1

Formation6DOF-v0:
  <<: *default
  # the recipe of configs/sac.yml (data, not updates, the cubic action map); not tuned or
  # measured for ddpg itself
  env_kwargs:                           # configs/sac.yml's env settings, all three
    actuators: {action_exponent: 3.0}
    reward: {guidance_max_speed: 0.2}
    observation: {guidance_features: true}
  n_timesteps: 1500000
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
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
