"""Index layout of the state and parameter vectors shared by the matrix model and the kernel.

State ``x`` (n, 26), float64:

====== ======= ===============================================================================
slice  symbol  meaning
====== ======= ===============================================================================
0:3    r_l     leader position, ECI [m]
3:6    v_l     leader velocity, ECI [m/s]
6:10   q_il    leader body attitude relative to ECI (scalar first); unused when the leader is
               held on LVLH (then the leader body frame is the LVLH frame)
10:13  w_l     leader inertial angular velocity in leader body axes [rad/s]; unused as for q_il
13:16  p       follower position relative to the leader, LVLH axes [m]
16:19  v       p_dot: rate of p's LVLH components (seen from the rotating frame) [m/s]
19:23  q_r     relative attitude conj(q_il) (x) q_if, follower body -> leader body
23:26  w_r     relative angular velocity w_f - R(q_r)^T w_l, follower body axes [rad/s]
====== ======= ===============================================================================

Action / input ``u`` (n, 6): follower force [N] (LVLH axes, or follower body axes when
``force_frame == "body"``) and follower torque [N m] (follower body axes).
"""

R_L = slice(0, 3)
V_L = slice(3, 6)
Q_L = slice(6, 10)
W_L = slice(10, 13)
P = slice(13, 16)
V = slice(16, 19)
Q_R = slice(19, 23)
W_R = slice(23, 26)
STATE_SIZE = 26

# parameter vector
MU, RE, J2, WE = 0, 1, 2, 3
M_F, M_L = 4, 5
J_F = slice(6, 15)
J_L = slice(15, 24)
CDA_F, CDA_L = 24, 25
CP_F = slice(26, 29)
CP_L = slice(29, 32)
USE_J2, USE_DRAG, USE_GG, USE_DRAG_TORQUE = 32, 33, 34, 35
LEADER_MODE, LEADER_ATTITUDE, FORCE_FRAME = 36, 37, 38
JINV_F = slice(39, 48)
JINV_L = slice(48, 57)
PARAM_SIZE = 57

LEADER_MODES = ("controlled", "free")
LEADER_ATTITUDES = ("lvlh", "inertial", "rigid")
FORCE_FRAMES = ("lvlh", "body")
