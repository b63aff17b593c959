# Search space of `python train.py --algo ppo --optimize` (agents/tune.py): see configs/search/sac.yml
# for the format. Keyed by env id like configs/ppo.yml; the values are laid over its recipe block.
Formation6DOF-v0:
  learning_rate: {low: 1.0e-4, high: 1.0e-3, log: true}
  n_steps: {choices: [128, 256, 512]}               # x 16 envs per update
  batch_size: {choices: [256, 512, 1024]}
  n_epochs: {choices: [5, 10, 20]}
  gamma: {choices: [0.95, 0.97, 0.98, 0.99]}
  gae_lambda: {choices: [0.9, 0.95, 0.98]}
  clip_range: {choices: [0.1, 0.2, 0.3]}
  policy_kwargs.log_std_init: {low: -1.5, high: 0.0}
  policy_kwargs.net_arch: {choices: {"64x64": {pi: [64, 64], vf: [64, 64]},
                                     "128x128": {pi: [128, 128], vf: [128, 128]},
                                     "64x64-vf256": {pi: [64, 64], vf: [256, 256]}}}
  env_kwargs.actuators.action_exponent: {choices: [1.0, 2.0, 3.0]}
  env_kwargs.reward.force_weight: {low: 0.02, high: 0.2, log: true}   # the fuel weight
