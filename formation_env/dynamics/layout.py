"""Index layout of the state and parameter vectors shared by the matrix model and the kernel.

Each packed vector is described once, block by block, with :class:`Layout`: the named index
constants below (``P``, ``MU``, ``J_F``, ...), the vector sizes and the tables in this docstring
all come from that description. The compiled kernel reads these names, never bare numbers.

Numba freezes these constants into the compiled code, and its on-disk cache (``cache=True``) is
keyed on the compiled function's own file only: after editing a layout here, also touch
``kernel.py`` and ``core.py`` (or delete their ``__pycache__``) so that they recompile.

Action / input ``u`` (n, 6): follower force [N] (LVLH axes, or follower body axes when
``force_frame == "body"``) and follower torque [N m] (follower body axes).
"""

from __future__ import annotations

from typing import NamedTuple


class Block(NamedTuple):
    """One block of a packed vector."""

    name: str
    start: int
    size: int
    symbol: str
    meaning: str
    label: str = ""  # a short name for error messages

    @property
    def index(self):
        """An int for a scalar, a slice for a block of several."""
        return self.start if self.size == 1 else slice(self.start, self.start + self.size)


class Layout:
    """Builds the named indices of a packed float64 vector from one description."""

    def __init__(self, title):
        self.title = title
        self.blocks: list[Block] = []
        self.size = 0

    def add(self, name, size, symbol, meaning, label=""):
        """Append a block of ``size`` floats; returns its index (int, or slice when size > 1)."""
        block = Block(name, self.size, size, symbol, meaning, label)
        self.blocks.append(block)
        self.size += size
        return block.index

    def table(self):
        """The layout as an rst table (slice, symbol, meaning)."""
        rows = [(f"{b.start}" if b.size == 1 else f"{b.start}:{b.start + b.size}", b.symbol,
                 b.meaning) for b in self.blocks]
        head = ("slice", "symbol", "meaning")
        w = [max(len(r[k]) for r in [*rows, head]) for k in range(3)]
        rule = " ".join("=" * n for n in w)

        def line(r):
            return " ".join(c.ljust(n) for c, n in zip(r, w, strict=True)).rstrip()

        return "\n".join([self.title, "", rule, line(head), rule,
                          *map(line, rows), rule])


# --- choices: name -> packed code (the kernel tests the named codes below) --------------------
#: ``leader_mode`` values (in the order errors and docs list them) and their codes.
LEADER_MODE_CODES = {"free": 1, "controlled": 0}
#: ``leader_attitude`` values and codes.
LEADER_ATTITUDE_CODES = {"lvlh": 0, "inertial": 1, "rigid": 2}
#: ``force_frame`` values and codes (the position in FORCE_FRAMES equals the code).
FORCE_FRAME_CODES = {"lvlh": 0, "body": 1}
LEADER_MODES = tuple(LEADER_MODE_CODES)
LEADER_ATTITUDES = tuple(LEADER_ATTITUDE_CODES)
FORCE_FRAMES = tuple(FORCE_FRAME_CODES)
FREE, CONTROLLED = LEADER_MODE_CODES["free"], LEADER_MODE_CODES["controlled"]
ATT_LVLH, ATT_INERTIAL, ATT_RIGID = (LEADER_ATTITUDE_CODES[k] for k in LEADER_ATTITUDES)
FRAME_LVLH, FRAME_BODY = FORCE_FRAME_CODES["lvlh"], FORCE_FRAME_CODES["body"]
assert all(FORCE_FRAMES.index(k) == v for k, v in FORCE_FRAME_CODES.items())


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
PARAMS = Layout("Parameters ``prm`` (PARAM_SIZE,), float64 (packed by ``ModelParams.pack``):")
MU = PARAMS.add("MU", 1, "mu", "Earth's gravitational parameter [m^3/s^2]")
RE = PARAMS.add("RE", 1, "R_E", "Earth's equatorial radius [m]")
J2 = PARAMS.add("J2", 1, "J_2", "second zonal harmonic [-]")
WE = PARAMS.add("WE", 1, "w_E", "Earth's rotation rate [rad/s]")
M_F = PARAMS.add("M_F", 1, "m_f", "follower mass [kg]")
M_L = PARAMS.add("M_L", 1, "m_l", "leader mass [kg]")
J_F = PARAMS.add("J_F", 9, "J_f", "follower inertia, row-major [kg m^2]")
J_L = PARAMS.add("J_L", 9, "J_l", "leader inertia, row-major [kg m^2]")
CDA_F = PARAMS.add("CDA_F", 1, "C_d A_f", "follower drag coefficient times area [m^2]")
CDA_L = PARAMS.add("CDA_L", 1, "C_d A_l", "leader drag coefficient times area [m^2]")
CP_F = PARAMS.add("CP_F", 3, "c_f", "follower centre of pressure, body axes [m]")
CP_L = PARAMS.add("CP_L", 3, "c_l", "leader centre of pressure, body axes [m]")
USE_J2 = PARAMS.add("USE_J2", 1, "use_j2", "1: J2 on")
USE_DRAG = PARAMS.add("USE_DRAG", 1, "use_drag", "1: drag on")
USE_GG = PARAMS.add("USE_GG", 1, "use_gg", "1: gravity-gradient torque on")
USE_DRAG_TORQUE = PARAMS.add("USE_DRAG_TORQUE", 1, "use_dtq", "1: drag torque on (with drag)")
LEADER_MODE = PARAMS.add("LEADER_MODE", 1, "mode", "leader mode, LEADER_MODE_CODES")
LEADER_ATTITUDE = PARAMS.add("LEADER_ATTITUDE", 1, "attitude",
                             "leader attitude, LEADER_ATTITUDE_CODES")
FORCE_FRAME = PARAMS.add("FORCE_FRAME", 1, "frame", "force frame, FORCE_FRAME_CODES")
JINV_F = PARAMS.add("JINV_F", 9, "J_f^-1", "inverse follower inertia, row-major [1/(kg m^2)]")
JINV_L = PARAMS.add("JINV_L", 9, "J_l^-1", "inverse leader inertia, row-major [1/(kg m^2)]")
USE_SRP = PARAMS.add("USE_SRP", 1, "use_srp", "1: solar radiation pressure on")
P_SUN = PARAMS.add("P_SUN", 1, "P_sun", "solar radiation pressure [N/m^2]")
CRA_F = PARAMS.add("CRA_F", 1, "C_r A_f", "follower reflectivity coefficient times SRP area [m^2]")
CRA_L = PARAMS.add("CRA_L", 1, "C_r A_l", "leader reflectivity coefficient times SRP area [m^2]")
SUN = PARAMS.add("SUN", 3, "s", "unit vector from the Earth to the Sun, ECI (fixed)")
PARAM_SIZE = PARAMS.size

__doc__ += f"\n{STATE.table()}\n\n{PARAMS.table()}\n"
