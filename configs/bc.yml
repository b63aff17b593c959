# Behaviour cloning + DAgger from the MPC (agents/bc.py: python -m agents.bc --scenario NAME),
# keyed by scenario over the default block. The data: a Minari dataset of MPC episodes
# (agents/datasets.py, formation/<scenario>/mpc-v0, env seeds dataset_seed...), generated when
# missing; the DAgger flights use env seeds dagger_seed + 1000 seed + ..., below the held-out
# 100000+. Results: docs/results/near-floor.md (benchmarks/near_floor.py).
default:
  dataset_episodes: 64      # MPC episodes of 2000 steps (about 2.5 s each on one core)
  dataset_seed: 0
  net_arch: [256, 256]
  epochs: 30
  batch_size: 1024
  learning_rate: 1.0e-3
  dagger_iterations: 3
  dagger_episodes: 16       # flown by the policy, labelled by the MPC, per iteration
  dagger_epochs: 20
  label_replan_every: 10    # the labelling MPC replans every 10 steps from the policy's state
  dagger_seed: 50000
hard: {}
realistic: {}
