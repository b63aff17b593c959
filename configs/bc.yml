# Behaviour cloning + DAgger from the MPC (agents/bc.py: python -m agents.bc --scenario NAME),
# keyed by scenario over the default block. The data: a Minari dataset of MPC episodes
# (agents/datasets.py, formation/<scenario>/mpc-v0, env seeds dataset_seed...), generated when
# missing; the DAgger flights use env seeds dagger_seed + 1000 seed + ..., below the held-out
# 100000+. Results: docs/results/near-floor.md (benchmarks/near_floor.py).
default:
  expert: mpc
  # The expert flies the MPC's plans with slack for its imitator: its success ball tightened to
  # half the tolerances (0.5 m, 0.5 cm/s; the MPC's default 0.7 ends about 0.7 m off, as the
  # floor does) and held over the last 360 s (hold_time; the task's window is 300 s, which the
  # MPC's default reaches at about 1690 s, just in time). It costs fuel: 1.09x the floor against
  # 1.02x (20 held-out episodes). With the default expert BC + 3 DAgger iterations (seed 0)
  # ended at a median 1.02 m, 5 % success on 20 held-out episodes; with margin_p 0.3 alone the
  # policies' failures arrived after 1700 s (docs/results/near-floor.md).
  expert_kwargs: {margin_p: 0.5, margin_v: 0.5, hold_time: 360.0}
  dataset_name: mpc_early   # formation/<scenario>/mpc_early-v0
  dataset_episodes: 64      # MPC episodes of 2000 steps (about 2.5 s each on one core)
  dataset_seed: 0
  net_arch: [256, 256]
  epochs: 30
  batch_size: 1024
  learning_rate: 1.0e-3
  dagger_iterations: 4
  dagger_episodes: 16       # flown by the policy, labelled by the MPC, per iteration
  dagger_epochs: 20
  label_replan_every: 10    # the labelling MPC replans every 10 steps from the policy's state
  dagger_seed: 50000
# Measured (benchmarks/near_floor.py, training seed 0, held-out env seeds 100000-100099):
# default 72 % success at 1.20x the floor after 4 DAgger iterations (cloning alone: 0 %);
# hard 83 % at 1.14x (cloning alone: 0 %).
hard: {}                    # the same recipe (see docs/results/near-floor.md)
realistic: {}               # not run
