# The default task flown with what a real follower has: navigation errors, imperfect thrusters
# and a spacecraft known only roughly. Every value below is a field of scenario.navigation,
# scenario.actuators or scenario.dispersion (docs/config.md), all zero (off) in default.yml.
# The models: formation_env/realism.py. The reward and the success use the true state.
description: >-
  Default task with carrier-phase differential GPS / star-tracker / gyro navigation errors
  (noise, per-episode bias, one-step delay), on-off thrusters with magnitude error and
  misalignment, torque noise, and per-episode dispersion of the follower's mass, inertia,
  centre of pressure and drag coefficient (the controllers keep the nominal model).
scenario:
  navigation:
    # Carrier-phase differential GPS relative navigation: centimetre position, mm/s velocity
    # (Busse, Lightsey & How, Navigation 50(2), 2003: about 2 cm and 0.5 mm/s in LEO hardware
    # in the loop; D'Amico et al., Acta Astronautica 82, 2013: PRISMA flight, cm to dm real
    # time). The bias stands for the slowly varying error the filter does not remove.
    position_noise: 0.02            # m, 1-sigma per axis
    velocity_noise: 0.001           # m/s
    position_bias: 0.01             # m, 1-sigma per axis of the per-episode bias
    velocity_bias: 0.0005           # m/s
    # Star trackers (a few arcsec cross-boresight, tens about the boresight) on both craft,
    # and gyros of about 0.001 deg/s (Markley & Crassidis, Fundamentals of Spacecraft
    # Attitude Determination and Control, 2014, ch. 4).
    attitude_noise_deg: 0.005       # deg (18 arcsec)
    attitude_bias_deg: 0.01         # deg (mounting and thermal misalignment)
    rate_noise_deg: 0.001           # deg/s
    rate_bias_deg: 0.0005           # deg/s (about 2 deg/h)
    delay: true                     # the navigation solution is one step (1 s) old
  actuators:
    # Cold-gas thrusters (New SMAD, Wertz, Everett & Puschell 2011, ch. 18-19): a few per cent
    # thrust magnitude error, a fraction of a degree of misalignment, 10 ms minimum on-time
    # (minimum impulse bit 0.5 N x 10 ms = 5 mN s); reaction-wheel torque noise (ripple,
    # cogging) 0.2 % of the 1e-4 N m limit: on J_z = 0.003 kg m^2 it kicks the rate by
    # 0.004 deg/s per step (1e-6 N m would kick it by 0.02 deg/s, a fifth of the 0.1 deg/s
    # success tolerance, and PD+ then succeeds in about half of the episodes).
    thrust_error_pct: 3.0           # %, per axis, per episode, uniform
    misalignment_deg: 0.5           # deg, per episode
    torque_noise: 2.0e-7            # N m, 1-sigma per axis, white
    pulse_width: 0.01               # s
  perturbations:
    drag_torque: true               # so that the centre-of-pressure dispersion acts
  dispersion:
    mass_pct: 5.0                   # %, propellant load
    inertia_pct: 10.0               # %, per principal axis
    cp_offset: 0.01                 # m, per body axis (nominal: at the centre of mass)
    drag_coefficient_pct: 20.0      # % (C_d is known to 10-30 %)
