"""Index layout of the state and parameter vectors shared by the matrix model and the kernel.

Each packed vector is described once, block by block, with a
:class:`~formation_env.dynamics.packing.Layout`: the named index constants (``P``, ``MU``,
``J_F``, ...), the vector sizes and the tables in this docstring all come from that description.
The compiled kernel reads these names, never bare numbers. The state is declared here; the
parameter vector in :mod:`formation_env.dynamics.params`, each block next to the fields it is
packed from, and its names are re-exported here (``L.MU``, ``L.USE_J2``, ``L.PARAM_SIZE``).

Numba freezes these constants into the compiled code; its on-disk cache (``cache=True``) keys
an entry on the compiled function's own file only, so :mod:`.compile_cache` keys every entry of
the package on all its numba sources as well: an edit here recompiles what uses it.

Action / input ``u`` (n, 6): follower force [N] (LVLH axes, or follower body axes when
``force_frame == "body"``) and follower torque [N m] (follower body axes).
"""

from __future__ import annotations

from formation_env.dynamics import params as _params
from formation_env.dynamics.packing import (  # noqa: F401 (re-exported: L.Layout, L.FREE, ...)
    ATT_INERTIAL,
    ATT_LVLH,
    ATT_RIGID,
    CONTROLLED,
    FORCE_FRAME_CODES,
    FORCE_FRAMES,
    FRAME_BODY,
    FRAME_LVLH,
    FREE,
    LEADER_ATTITUDE_CODES,
    LEADER_ATTITUDES,
    LEADER_MODE_CODES,
    LEADER_MODES,
    Block,
    Layout,
)

# --- state x (n, 26) ------------------------------------------------------------------------------
STATE = Layout("State ``x`` (n, STATE_SIZE), float64:")
R_L = STATE.add("R_L", 3, "r_l", "leader position, ECI [m]", "leader position")
V_L = STATE.add("V_L", 3, "v_l", "leader velocity, ECI [m/s]", "leader velocity")
Q_L = STATE.add("Q_L", 4, "q_il", "leader body attitude relative to ECI (scalar first); unused "
                "when the leader is held on LVLH (then its body frame is the LVLH frame)",
                "leader quaternion")
W_L = STATE.add("W_L", 3, "w_l", "leader inertial angular velocity in leader body axes [rad/s]; "
                "unused as for q_il", "leader angular velocity")
P = STATE.add("P", 3, "p", "follower position relative to the leader, LVLH axes [m]",
              "relative position")
V = STATE.add("V", 3, "v", "p_dot: rate of p's LVLH components (seen from the rotating frame) "
              "[m/s]", "relative velocity")
Q_R = STATE.add("Q_R", 4, "q_r", "relative attitude conj(q_il) (x) q_if, follower body -> "
                "leader body", "relative quaternion")
W_R = STATE.add("W_R", 3, "w_r", "relative angular velocity w_f - R(q_r)^T w_l, follower body "
                "axes [rad/s]", "relative angular velocity")
STATE_SIZE = STATE.size

# --- parameter vector prm (PARAM_SIZE,) or (n, PARAM_SIZE) ----------------------------------------
# Declared in params.py, each block beside the fields it is packed from; its index names (MU,
# USE_J2, ...) are re-exported here so that every reader finds both layouts under ``L.``.
PARAMS = _params.PARAMS
assert not set(PARAMS.indices()) & set(globals()), "a parameter block shadows a name of layout"
globals().update(PARAMS.indices())
PARAM_SIZE = PARAMS.size

__doc__ += f"\n{STATE.table()}\n\n{PARAMS.table()}\n"
