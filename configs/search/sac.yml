# SAC search space of `python train.py --algo sac --optimize` (agents/tune.py), keyed by env id
# like configs/sac.yml. Each entry is a dotted path into the recipe (policy_kwargs.net_arch,
# env_kwargs.reward.guidance_max_speed) with either `choices` (a list of numbers or strings, or
# a mapping of names to values: Optuna stores the name) or a range `low`, `high` (integers when
# both are; optional `log: true` or `step`). The sampled values are laid over the recipe block
# and -params; an entry that -params or --env-kwargs sets keeps that value in every trial.
default: &default {}

Formation6DOF-v0:
  <<: *default
  learning_rate: {low: 2.0e-4, high: 3.0e-3, log: true}
  batch_size: {choices: [256, 512, 1024, 2048]}
  gamma: {choices: [0.95, 0.97, 0.98, 0.99]}
  tau: {choices: [0.005, 0.01, 0.02]}
  n_steps: {choices: [1, 4, 8, 16]}                 # n-step returns
  ent_coef: {choices: [auto, auto_0.1, auto_0.02]}
  policy_kwargs.net_arch: {choices: {"64x64": [64, 64], "128x128": [128, 128],
                                     "256x256": [256, 256], "64x64x64": [64, 64, 64]}}
  # the env settings that belong to the recipe (physics, limits and tolerances stay the task's)
  env_kwargs.actuators.action_exponent: {choices: [1.0, 2.0, 3.0]}
  env_kwargs.reward.guidance_max_speed: {low: 0.1, high: 0.3, step: 0.05}    # m/s

Pendulum-v1:
  <<: *default
  learning_rate: {low: 1.0e-4, high: 3.0e-3, log: true}
  gamma: {choices: [0.95, 0.98, 0.99]}
