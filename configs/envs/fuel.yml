# The fuel-optimal task: the default physics, start, target and success test, but the follower is
# due at the target at a FIXED time and every m/s of delta-v is priced, so arriving late (and
# drifting on the natural relative motion meanwhile) is the point. Success is the default one:
# every tolerance (1 m, 1 cm/s, 1 deg, 0.1 deg/s) held over the last 300 s of the 2000 s
# episode, so agents/optimal.py's fuel floor (about 0.33 m/s over the start anomaly; PD+ 3.7x
# that) is the least delta-v of any policy that succeeds.
#
# Reward (per 1 s step; the attitude part is the default one: torque costs no delta-v):
# * fuel: -100 per m/s of delta-v (reward.fuel_weight; |F| dt / m_f, the env's info["delta_v"]
#   increment); the default's effort price on |a_F| is off (force_weight 0). The floor costs
#   about -33, PD+ about -125.
# * hold bonus: +1 per step inside every success tolerance from t = 1700 s on (reward.hold_bonus,
#   task.arrival_time = 2000 - 300 s, the start of the success window): +300 for a success, the
#   price of 3 m/s of delta-v, more than 8 floors, so succeeding pays whatever it costs; among
#   the policies that succeed the fuel term ranks them, cheapest first.
# * progress: +1 per metre of |e_p| closed in the step (reward.progress_weight, in
#   reward_position): it pays the approach at once (under any discount) but sums to
#   |e_p(0)| - |e_p(end)| whatever the path and timing, so among the policies that end inside
#   the 1 m ball it changes the return by at most 1 (1 cm/s of delta-v).
# * position terms (linear and kernels) count from the arrival time on only, weakened (0.05
#   linear, kernels 0.01 + 0.01: at most +6 over the window for sitting on p_d instead of at
#   the ball's edge, about what the extra delta-v of centring costs) against +300 for being
#   inside the ball.
# * guidance: v_c = -sat(0.04 e_p, 0.08 m/s), the speed limit about
#   |p_d - p_0| / t_arrival = 138 m / 1700 s, so following it arrives near the arrival time,
#   not 1200 s early as the default 0.3 m/s field does; weight 0.02 (default 1.0): -0.067 per
#   step and m/s of mismatch, so a 1 cm/s departure from the field costs 1.1 over the 1700 s
#   transfer, the price of 1.1 cm/s of delta-v: the policy may leave the straight line where
#   the natural drift is cheaper.
# * terminal: ending (collision, escape, tumbling) pays (min(r, 0) - r_max) / (1 - 0.995) with
#   r_max = 0.02 + 1 + 1 = 2.02: never worth it.
# Measured (python benchmarks/fuel_task.py --mpc, env seeds 1000-1001): undiscounted return of
# the floor's forces 2239 / 2229, PD+ 2175 / 2157 (3.2x / 3.0x the floor's delta-v), the MPC
# baseline 2240 / 2230 (1.02x): the return ranks the floor ~65 above PD+; MPC, ending 0.3 m
# deeper inside the ball for 2 % more delta-v, scores ~1 above it (the kernels and the linear
# term, worth ~1-2 cm/s of delta-v): the return's optimum lies within a few per cent of the floor.
# The attitude terms (~1850, the default ones) are the same for every policy that uses the PD+
# attitude law.
# Observation: the guidance errors and the time to go, (2000 s - t) / 2000 s and
# (1700 s - t) / 2000 s (observation.time_to_go), so the value of a state is a function of it.
description: >-
  Fuel-optimal transfer: default physics and success test, arrival at t = 1700 s (the last
  300 s held), -100 per m/s of delta-v, +1 per step inside the tolerances from the arrival on,
  slow (0.08 m/s) weak guidance, time to go observed.
task:
  arrival_time: 1700.0              # s: the position terms and the hold bonus count from here
reward:
  guidance_max_speed: 0.08          # m/s: v_c = -sat(0.04 e_p, 0.08 m/s)
  velocity_weight: 0.02             # -0.02 |v - v_c| / 0.3 m/s
  position_weight: 0.05             # -0.05 |e_p| / 100 m, from the arrival time on
  position_kernel_weights: [0.01, 0.01]
  progress_weight: 1.0              # +1 per metre closed
  force_weight: 0.0                 # replaced by the fuel term
  fuel_weight: 100.0                # -100 |F| dt / m_f per step [per m/s]
  hold_bonus: 1.0                   # +1 per step inside every success tolerance (t >= 1700 s)
  terminal_gamma: 0.995
observation:
  guidance_features: true
  time_to_go: true
