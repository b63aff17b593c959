# SAC hyperparameters, keyed by env id (rl-baselines3-zoo schema; see agents/hyperparams.py).
# On one CPU core SAC's wall time is its gradient steps (about 120/s with [64, 64] nets, about
# 80/s with [128, 128], 30-40/s with SB3's default [256, 256]; the batch size matters little),
# while the batched env makes ~50k env-steps/s. So the defaults buy data, not updates: 32 envs,
# one gradient step (batch 1024) per 32 env steps, 8-step returns, normalised observations and
# rewards. With the env's linear action map SAC held the pose but never succeeded (1.5 M steps,
# 625 s, seed 1: 0.08 m / 0.25 deg, z rate ~0.9 deg/s > 0.1 deg/s: one full-torque step about z
# is 1.9 deg/s). With the cubic map below, 1.25 M steps (the main job; 10 episodes): seeds 0 and
# 2 100 % success, seed 1 0 % (0.68 m, 2.9 deg off, still improving). benchmarks/learning.py,
# 3 seeds x 20 episodes: 10 min -> 2 of 3 seeds 100 %; 20 min (2.6-3.2 M steps) -> 100 % on all
# three, 2 cm / 0.01 deg, delta-v 1.11x PD+'s.
default: &default
  policy: MlpPolicy
  n_timesteps: 100000

Formation6DOF-v0:
  <<: *default
  n_timesteps: 1250000      # the main job's budget: ~9 min on one core (~2,400 steps/s)
  env_kwargs:               # the cubic action map u = limit a^3 (the env's default is linear):
    actuators: {action_exponent: 3.0}  # fine torque near zero, where J_z = 0.003 kg m^2
  n_envs: 32                # env data is cheap (batched core: ~50k env-steps/s) ...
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

Pendulum-v1:
  <<: *default
  n_timesteps: 20000
  learning_rate: 1.0e-3
  policy_kwargs:
    net_arch: [64, 64]
