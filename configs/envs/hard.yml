# The default task with a five times weaker thruster: 0.1 N per axis (1e-3 m/s^2 on 100 kg),
# about twice the force that holds p_d = [100, 70, 50] m on the e = 0.2 orbit at perigee
# (about 0.045 N), so braking has to start early. Everything else as in default.yml.
description: Default task with 0.1 N per axis of thrust.
scenario:
  actuators:
    max_force: 0.1
