"""The batched step of the docking task: n envs, one numpy pass per substep, under every
adapter (the single env, the vector env and the SB3 VecEnv are this batch with n rows).

A step: the action map (clipped to [-1, 1], ``sign(a) |a|^k``), the run-time-assurance shield
when ``docking.shield`` is on (:mod:`formation_env.dock.shield`), then each RK4 substep of the
physics core (:func:`formation_env.dynamics.kernel.rk4_batch`) checked along its chord
(:func:`formation_env.task.docking.segment_events`); a row ends at its first event, with the
state at the end of that substep. Rows are independent (elementwise numpy, each env its own
generator): a row gives the same bits in any batch.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from formation_env import start as core_start
from formation_env import validation
from formation_env.dock import shield as dock_shield
from formation_env.dock.config import DockConfig
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import dcm_to_quat, lvlh_basis, quat_mul, rotvec_to_quat
from formation_env.dynamics.model import leader_kinematics
from formation_env.stepping import input_of_action
from formation_env.task import docking as T
from formation_env.task import docking_terms as DT

_DEG = math.pi / 180.0

# --- the random numbers of one env's start, in draw order ----------------------------------------
DRAWS = L.Layout("Random numbers of one docking start, in draw order:")
D_NU = DRAWS.add("nu", 1, "U(true_anomaly_deg)", "start true anomaly [deg]")
D_ATT_AXIS = DRAWS.add("target_axis", 3, "N(0, 1)", "target start rotation axis")
D_ATT_ANGLE = DRAWS.add("target_angle", 1, "U(0, 1)", "target start angle (fraction)")
D_SPIN_AXIS = DRAWS.add("spin_axis", 3, "N(0, 1)", "tumbling axis (target body)")
D_RANGE = DRAWS.add("range", 1, "U(0, 1)", "start range (fraction)")
D_CAP = DRAWS.add("cap", 2, "U(0, 1)", "start direction: cos of the angle, azimuth")
D_NOISE = DRAWS.add("noise", 9, "U(-1, 1)", "velocity, attitude and rate noise")
DRAW_SIZE = DRAWS.size


class DockParams(NamedTuple):
    """What the docking step needs, derived once from a :class:`DockConfig`: the config, the
    packed model row (1, PARAM_SIZE), the :class:`~formation_env.task.docking.Geometry`, the
    action map (scale (6,), exponent k), dt [s], RK4 substeps, the time limit [steps], the
    chaser mass [kg]."""

    config: DockConfig
    model: np.ndarray
    geometry: T.Geometry
    scale: np.ndarray
    k: float
    dt: float
    substeps: int
    limit: int
    mass: float


def dock_params(config: DockConfig) -> DockParams:
    sc = config.physics()
    act = sc.actuators
    return DockParams(config, sc.model_params().pack()[None, :], T.geometry(config),
                      np.array([act.max_force] * 3 + [act.max_torque] * 3),
                      float(act.action_exponent), float(sc.dt), int(sc.substeps),
                      int(config.docking.max_episode_steps), float(sc.follower.mass))


def draw(rng: np.random.Generator, config: DockConfig) -> np.ndarray:
    """One env's start draws (DRAW_SIZE,), in the order of :data:`DRAWS`."""
    row = np.empty(DRAW_SIZE)
    lo, hi = config.scenario.orbit.true_anomaly_deg
    row[D_NU] = rng.uniform(lo, hi)
    row[D_ATT_AXIS] = rng.normal(size=3)
    row[D_ATT_ANGLE] = rng.uniform()
    row[D_SPIN_AXIS] = rng.normal(size=3)
    row[D_RANGE] = rng.uniform()
    row[D_CAP] = rng.uniform(size=2)
    row[D_NOISE] = rng.uniform(-1.0, 1.0, 9)
    return row


def _unit_rows(v):
    return v / np.maximum(T.norm(v), 1e-300)[:, None]


def _perpendicular(a):
    """Two unit vectors completing the unit vector a (3,) to a right-handed basis."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _target_attitude(x, D, dp: DockParams):
    """Write the target's start attitude and rate into x; return R_lb (n, 3, 3)."""
    d, g = dp.config.docking, dp.geometry
    n = x.shape[0]
    if g.lvlh:
        return np.broadcast_to(np.eye(3), (n, 3, 3))
    angle = D[:, D_ATT_ANGLE] * (d.target_attitude_range_deg * _DEG)
    dq = rotvec_to_quat(_unit_rows(D[:, D_ATT_AXIS]) * angle[:, None])  # body rel. LVLH
    x[:, L.Q_L] = quat_mul(dcm_to_quat(lvlh_basis(x[:, L.R_L], x[:, L.V_L])), dq)
    R_lb = T.dcm(dq)
    if d.target_attitude == "tumbling":
        model = np.broadcast_to(dp.model, (n, L.PARAM_SIZE))
        w_lvlh = leader_kinematics(x, model)["w"]
        spin = _unit_rows(D[:, D_SPIN_AXIS]) * (d.tumble_rate_deg * _DEG)
        x[:, L.W_L] = T.mtv(R_lb, w_lvlh) + spin
    return R_lb


def start_states(D, dp: DockParams) -> np.ndarray:
    """The physical start states (n, 26) of the draws D (n, DRAW_SIZE): the target on its orbit
    with its start attitude (and spin), the chaser's port at the drawn range and direction from
    the target's port (target body axes), its attitude q_dock times the noise rotation, at rest
    in LVLH plus the velocity noise."""
    d, g = dp.config.docking, dp.geometry
    n = D.shape[0]
    x = np.zeros((n, L.STATE_SIZE))
    shim = SimpleNamespace(config=dp.config, model=dp.model[0])
    x[:, L.R_L], x[:, L.V_L] = core_start.leader_orbit_states(shim, D[:, D_NU] * _DEG)
    x[:, L.Q_L] = (1.0, 0.0, 0.0, 0.0)
    R_lb = _target_attitude(x, D, dp)
    lo, hi = d.start_range
    rng = lo + D[:, D_RANGE] * (hi - lo)
    cos_a = 1.0 - D[:, D_CAP.start] * (1.0 - math.cos(d.start_cone_deg * _DEG))
    sin_a = np.sqrt(np.maximum(1.0 - cos_a * cos_a, 0.0))
    beta = 2.0 * math.pi * D[:, D_CAP.start + 1]
    e1, e2 = _perpendicular(g.a_t)
    direction = (cos_a[:, None] * g.a_t + (sin_a * np.cos(beta))[:, None] * e1
                 + (sin_a * np.sin(beta))[:, None] * e2)
    noise = D[:, D_NOISE]
    q_r = quat_mul(g.q_dock, rotvec_to_quat(noise[:, 3:6] * (d.start_attitude_noise_deg * _DEG)))
    x[:, L.Q_R] = q_r
    c_b = g.r_t + rng[:, None] * direction - T.mv(T.dcm(q_r), np.broadcast_to(g.r_c, (n, 3)))
    x[:, L.P] = T.mv(R_lb, c_b)
    x[:, L.V] = noise[:, 0:3] * d.start_velocity_noise
    x[:, L.W_R] = noise[:, 6:9] * (d.start_rate_noise_deg * _DEG)
    return x


class Result(NamedTuple):
    """What a batch step returns, n rows (arrays the batch does not keep)."""

    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list


class DockBatch:
    """n docking envs: their states, step counters and generators.

    Args:
        config: a validated :class:`DockConfig`.
        n: the number of envs.
    """

    def __init__(self, config: DockConfig, n: int):
        self.dp = dock_params(config)
        self.n = n
        self.x = np.zeros((n, L.STATE_SIZE))
        self.t = np.zeros(n, dtype=np.int64)
        self.delta_v = np.zeros(n)
        self.interventions = np.zeros(n, dtype=np.int64)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self._model = np.repeat(self.dp.model, n, 0)  # C-contiguous: one compiled signature
        self._ps: T.PortState | None = None  # the port state of self.x (None: stale)
        #: True: every info also carries ``"state"``, the env's physical state (26,) after the
        #: step or the reset (a copy): what a replay draws (``formation-evaluate --rerun``
        #: sets it); off by default, so the infos stay scalars and cost no copy
        self.info_state = False

    def port_state(self, x=None) -> T.PortState:
        """The port state of the envs' states (or of x)."""
        if x is None:
            if self._ps is None:
                self._ps = T.port_state(self.x, self._model, self.dp.geometry)
            return self._ps
        return T.port_state(x, self._model[: x.shape[0]], self.dp.geometry)

    def reset_rows(self, idx) -> tuple[np.ndarray, list]:
        """Start envs idx (each from its generator): their observations and infos."""
        idx = np.asarray(idx, dtype=np.int64)
        D = np.array([draw(self.rngs[i], self.dp.config) for i in idx]).reshape(-1, DRAW_SIZE)
        return self.set_rows(idx, start_states(D, self.dp))

    def set_rows(self, idx, x) -> tuple[np.ndarray, list]:
        """Start envs idx from the physical states x (len(idx), 26) (checked by the caller):
        their observations and infos."""
        idx = np.asarray(idx, dtype=np.int64)
        self.x[idx] = x
        self._ps = None
        self.t[idx] = 0
        self.delta_v[idx] = 0.0
        self.interventions[idx] = 0
        x = self.x[idx]  # a copy: the infos' states stay the start's
        ps = T.port_state(x, self._model[: len(idx)], self.dp.geometry)
        gd = DT.guidance(ps, self.dp.geometry, self.dp.config.reward)
        obs = self._observe(ps, gd, self.t[idx])
        infos = [self._info(ps, k, 0.0, 0, 0, None, x[k]) for k in range(len(idx))]
        return obs, infos

    def _observe(self, ps, gd, steps):
        c = self.dp.config
        return DT.observe(ps, gd, self.dp.geometry, c.observation, steps, self.dp.limit)

    def applied(self, action) -> np.ndarray:
        """The applied commands (n, 6) (units of the limits) of an action (n, 6), checked."""
        a = validation.check_action(action, self.n)
        if not np.isfinite(a).all():
            raise ValueError(validation.nonfinite_action_message(a))
        a = np.clip(a, -1.0, 1.0)
        k = self.dp.k
        return a if k == 1.0 else np.sign(a) * np.abs(a) ** k

    def step(self, action) -> Result:
        """One control step of every env."""
        dp, g = self.dp, self.dp.geometry
        a = self.applied(action)
        ps0 = self.port_state()
        shield = None
        if dp.config.docking.shield:
            shield = dock_shield.filter_commands(self.x, ps0, a, dp)
            a = shield.applied
            self.interventions += shield.intervened
        U = input_of_action(a, dp.scale, 1.0)
        x, code, events, ps = self._integrate(ps0, U)
        self.x, self._ps = x, ps
        self.t += 1
        ddv = dp.scale[0] * T.norm(a[:, :3]) * dp.dt / dp.mass
        self.delta_v += ddv
        gd = DT.guidance(ps, g, dp.config.reward)
        dense = DT.dense_terms(ps, gd, a, dp.config.reward)
        r = dense.sum(1)
        term_r = DT.terminal_term(r, code, events.docked, dp.config.reward)
        terminated = (code != 0) | events.docked
        truncated = ~terminated & (self.t >= dp.limit)
        obs = self._observe(ps, gd, self.t)
        states = self.x.copy() if self.info_state else [None] * self.n  # set_rows writes
        infos = [self._info(ps, i, float(term_r[i]), int(code[i]), 1, (events, shield),
                            states[i]) for i in range(self.n)]
        names = [f"reward_{name}" for name in T.TERM_NAMES[:-1]]
        for info, row in zip(infos, dense.tolist(), strict=True):
            info.update(zip(names, row, strict=True))
        return Result(obs, r + term_r, terminated, truncated, infos)

    def _integrate(self, ps0, U):
        """The substeps of one step under U, each chord checked: (states, codes, Events of
        each row's first event or the last substep, the port state of the states)."""
        dp = self.dp
        h = dp.dt / dp.substeps
        x = self.x.copy()
        x1 = np.empty_like(x)
        ended = np.zeros(self.n, dtype=np.bool_)
        first = None
        for k in range(dp.substeps):
            kernel.rk4_batch(x, U, dp.model, h, 1, x1)
            bad = ~np.isfinite(x1).all(1)
            x1[bad] = x[bad]
            ps1 = self.port_state(x1)
            ev = T.segment_events(ps0, ps1, dp.geometry)
            ev = ev._replace(code=ev.code | np.where(bad, T.NONFINITE, 0),
                             frac=(k + ev.frac) * h)
            new = ~ended & ((ev.code != 0) | ev.docked)
            first = ev if first is None else T.Events(*(np.where(new, e, f) for e, f in
                                                       zip(ev, first, strict=True)))
            early = ended.any()
            x = np.where(ended[:, None], x, x1)
            ended |= new
            ps0 = ps1
        # rows that ended before the last substep keep that substep's state
        ps = self.port_state(x) if early else ps1
        return x, first.code, first, ps

    def _info(self, ps, i, term_r, code, stepped, extra, state) -> dict:
        """Row i's info; ``state`` (26,) its physical state (``info["state"]`` where
        :attr:`info_state` is on)."""
        info = {
            "is_success": False, "termination": T.reason_names(code),
            "range": float(ps.range[i]), "position_error": float(ps.range[i]),
            "axial": float(ps.s[i]),
            "lateral": float(ps.lateral[i]), "closing_speed": float(ps.closing[i]),
            "attitude_error": float(np.degrees(ps.theta[i])),
            "rate_error": float(np.degrees(ps.rate[i])),
            "delta_v": float(self.delta_v[i]) if stepped else 0.0,
            "shield_interventions": int(self.interventions[i]) if stepped else 0,
        }
        if self.info_state:
            info["state"] = state
        if extra is not None:
            events, shield = extra
            info["is_success"] = bool(events.docked[i])
            info["reward_terminal"] = term_r
            if events.contact[i] or code:
                info.update(event_time=float(events.frac[i]),
                            contact_lateral=float(events.lateral[i]),
                            contact_speed=float(events.closing[i]))
            if shield is not None:
                info.update(shield_intervened=bool(shield.intervened[i]),
                            shield_correction=float(shield.correction[i]))
        return info
