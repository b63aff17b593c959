# The seed paper's section-4 scenario, literally: the leader perfectly controlled on its
# Keplerian orbit (the follower feels its FULL J2 and drag, about 1.4e-2 m/s^2 at perigee, i.e.
# about 1.4 N on 100 kg: docs/model.md, correction 22), starting at perigee, the follower
# exactly 10 m behind with the leader's inertial velocity and attitude (no start noise). 2 N per
# axis to hold against it.
# Everything not listed keeps the default (configs/envs/default.yml).
description: >-
  The seed's literal scenario: controlled leader, follower under full J2 and drag, start at
  perigee without noise, 2 N per axis.
scenario:
  leader_mode: controlled
  orbit:
    true_anomaly_deg: [0.0, 0.0]
  actuators:
    max_force: 2.0
task:
  start_position_noise: 0.0
  start_velocity_noise: 0.0
  start_attitude_noise_deg: 0.0
  start_rate_noise_deg: 0.0
