# A2C: synchronous advantage actor-critic on 16 batched envs, normalised observations and
# returns; short rollouts (n_steps 8) and RMSprop as in SB3's defaults.
default: &default
  policy: MlpPolicy
  n_timesteps: 1000000

Formation6DOF-v0:
  <<: *default
  n_timesteps: 1500000
  n_envs: 16
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 8
  gamma: 0.97
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    log_std_init: -0.5
    net_arch: {pi: [64, 64], vf: [64, 64]}
