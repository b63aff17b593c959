# PPO: 16 batched envs in one process, observation and return normalisation, gamma 0.97,
# n_steps 256 x 16 envs per update, batch 512, 10 epochs, lr 3e-4, initial log-std -0.5 (the
# recipe that learned a prototype of this task in 6-8 minutes). The run stops when solved
# (train.py's rule: success >= 95 % in two consecutive 20-episode evaluations) or at the cap.
# Measurements: README, Results (benchmarks/learning.py).
default: &default
  policy: MlpPolicy
  n_timesteps: 1000000

Formation6DOF-v0:
  <<: *default
  n_timesteps: 2000000      # the cap: ~5 min on one core (~7,000 env-steps/s)
  # The env's reward is kept. Its fuel weight (reward.force_weight 0.05): 100 % on 3 seeds x
  # 10 min at delta-v 1.41x PD+'s; 0.2 gave 1.13x but one seed of three held 3 m off the target
  # (0 %), and 0.1 failed its first seed (45 m off). A slower guidance field (0.15 m/s, see
  # sac.yml) held seed 0 25-30 m off the target at 1.1 M steps (0 %, attitude learned), where
  # the env's 0.3 m/s had solved it from about 0.6 M steps.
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
