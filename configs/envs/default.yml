# Formation6DOF-v0, default task: every field with its default value (declared once, in
# formation_env/config.py and formation_env/dynamics/params.py; a test holds the two equal).
# Units: SI unless a name ends in _deg.
# Other scenario files list only what they change.
name: default
description: >-
  Seed orbit (r_p 6621 km, e 0.2, i 10 deg), J2 and drag on both spacecraft (free leader held on
  LVLH), 0.5 N / 1e-4 N m per axis, 1 s steps; fly from 10 m behind the leader to
  p_d = [100, 70, 50] m, q_d = [0, 1, 0, 0] and hold it.
scenario:
  orbit:
    perigee_radius: 6621000.0       # m (6371 km + 250 km)
    eccentricity: 0.2
    inclination_deg: 10.0
    raan_deg: 0.0
    argp_deg: 0.0
    true_anomaly_deg: [0.0, 360.0]  # start true anomaly ~ uniform [low, high)
  leader:
    mass: 100.0                     # kg
    inertia: [0.06, 0.06, 0.003]    # kg m^2 (diagonal, or a 3x3 matrix)
    drag_area: 1.0                  # m^2
    drag_coefficient: 2.2
    cp_offset: [0.0, 0.0, 0.0]      # m, body axes
    srp_area: 1.0                   # m^2, facing the Sun (solar radiation pressure)
    reflectivity: 1.3               # C_r (1 absorbing, 2 mirror)
  follower:
    mass: 100.0
    inertia: [0.06, 0.06, 0.003]
    drag_area: 1.0
    drag_coefficient: 2.2
    cp_offset: [0.0, 0.0, 0.0]
    srp_area: 1.0
    reflectivity: 1.3
  perturbations:
    j2: true
    j3: false                       # third zonal harmonic (J3 = -2.53266e-6)
    drag: true
    gravity_gradient: true
    drag_torque: false
    srp: false                      # solar radiation pressure (cannonball, no eclipse)
    sun_direction: [1.0, 0.0, 0.0]  # Earth -> Sun, ECI, fixed
  actuators:
    max_force: 0.5                  # N per axis (action 1.0)
    max_torque: 1.0e-4              # N m per axis
    force_frame: lvlh               # lvlh | body
    action_exponent: 1.0            # u = limit sign(a) |a|^k: 1 linear, 3 cubic (fine near 0)
  leader_mode: free                 # free (both perturbed) | controlled (the seed's)
  leader_attitude: lvlh             # lvlh | inertial | rigid
  dt: 1.0                           # s, control step (zero-order hold)
  substeps: 2                       # RK4 substeps per step
task:
  start_position: [0.0, -10.0, 0.0] # m, LVLH (10 m behind along-track)
  start_position_noise: 1.0         # m, uniform half-width per axis
  start_velocity_noise: 0.01        # m/s, around the co-moving velocity
  start_attitude_noise_deg: 5.0     # deg, per rotation-vector axis
  start_rate_noise_deg: 0.3         # deg/s, per axis
  target_position: [100.0, 70.0, 50.0]   # m, LVLH
  target_quaternion: [0.0, 1.0, 0.0, 0.0] # follower body rel. leader body, scalar first
  randomize_target: false
  target_position_range: 50.0       # m, half-width per axis (randomised target)
  target_attitude_range_deg: 180.0  # deg, largest random rotation (randomised target)
  keep_out_radius: 2.0              # m, collision sphere around the leader
  escape_radius: 1000.0             # m from the target
  max_rate: 1.0                     # rad/s, tumbling limit on |w_r|
  success_position: 1.0             # m
  success_velocity: 0.01            # m/s
  success_attitude_deg: 1.0         # deg
  success_rate_deg: 0.1             # deg/s
  success_hold_time: 300.0          # s
  max_episode_steps: 2000           # steps of dt: the time limit (truncation)
reward:
  guidance_position_gain: 0.04      # 1/s:  v_c = -sat(0.04 e_p, 0.3 m/s)
  guidance_max_speed: 0.3           # m/s
  guidance_attitude_gain: 0.08      # 1/s:  w_c = -sat(0.08 phi, 0.03 rad/s)
  guidance_max_rate: 0.03           # rad/s
  position_weight: 0.1              # -0.1 |e_p| / 100 m
  position_scale: 100.0
  attitude_weight: 0.1              # -0.1 theta / pi
  velocity_weight: 1.0              # -1.0 |v - v_c| / 0.3 m/s
  velocity_scale: 0.3
  rate_weight: 1.0                  # -1.0 |w_r - w_c| / 0.03 rad/s
  rate_scale: 0.03
  position_kernel_weights: [0.5, 0.5]     # 0.5 exp(-|e_p| / 1 m) + 0.5 exp(-|e_p| / 0.1 m)
  position_kernel_scales: [1.0, 0.1]
  attitude_kernel_weights: [0.5, 0.5]     # 0.5 exp(-theta / 1 deg) + 0.5 exp(-theta / 0.1 deg)
  attitude_kernel_scales_deg: [1.0, 0.1]
  force_weight: 0.05                # -0.05 |a_F|
  torque_weight: 0.01               # -0.01 |a_T|
  terminal_gamma: 0.99              # terminal reward (min(r, 0) - r_max) / (1 - gamma)
observation:
  position_scale: 100.0             # e_p / 100 m
  velocity_scale: 0.3               # v / 0.3 m/s
  rate_scale: 0.1                   # w_r / 0.1 rad/s
  fine_position: 3.0                # tanh(e_p / 3 m)
  fine_velocity: 0.03               # tanh(v / 0.03 m/s)
  fine_angle: 0.05                  # tanh(phi / 0.05 rad)
  fine_rate: 0.003                  # tanh(w_r / 0.003 rad/s)
  target_scale: 100.0               # p_d / 100 m (randomised target)
  clip: 10.0                        # bound of the coarse features
  guidance_features: false          # true: observe v - v_c and w_r - w_c (12 more features)
