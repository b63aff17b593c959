# Search space of `python train.py --algo tqc --optimize` (agents/tune.py): see configs/search/sac.yml
# for the format. Keyed by env id like configs/tqc.yml; the values are laid over its recipe block.
Formation6DOF-v0:
  learning_rate: {low: 2.0e-4, high: 3.0e-3, log: true}
  batch_size: {choices: [256, 512, 1024, 2048]}
  gamma: {choices: [0.95, 0.97, 0.98, 0.99]}
  tau: {choices: [0.005, 0.01, 0.02]}
  n_steps: {choices: [1, 4, 8, 16]}                 # n-step returns
  policy_kwargs.net_arch: {choices: {"64x64": [64, 64], "128x128": [128, 128],
                                     "256x256": [256, 256]}}
  env_kwargs.actuators.action_exponent: {choices: [1.0, 2.0, 3.0]}
  env_kwargs.reward.guidance_max_speed: {low: 0.1, high: 0.3, step: 0.05}    # m/s
  top_quantiles_to_drop_per_net: {low: 0, high: 5}
