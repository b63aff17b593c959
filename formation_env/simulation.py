"""The public simulation API: propagate a configured formation under force and torque histories.

Example::

    import numpy as np
    from formation_env.simulation import seed_scenario, simulate

    params, x0 = seed_scenario(leader_mode="free")
    traj = simulate(params, x0, t=np.arange(0.0, 2001.0, 1.0))
    traj.p[-1]        # relative position at 2000 s, LVLH [m]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_env.config import OrbitConfig, TaskConfig
from formation_env.dynamics import layout as L
from formation_env.dynamics.integrators import rk4_step, solve_adaptive
from formation_env.dynamics.model import leader_attitude, leader_kinematics
from formation_env.dynamics.orbit import Elements
from formation_env.dynamics.params import ModelParams, Perturbations
from formation_env.dynamics.state import co_moving_velocity, state_from_elements


@dataclass(frozen=True)
class Trajectory:
    """A simulated trajectory; every array has the time axis first.

    Attributes:
        t: (m,) times [s].
        p, v: (m, 3) relative position [m] and velocity [m/s], LVLH.
        q: (m, 4) relative attitude conj(q_il) (x) q_if, scalar first.
        w: (m, 3) relative angular velocity, follower body axes [rad/s].
        leader_r, leader_v: (m, 3) leader ECI position [m] and velocity [m/s].
        leader_q, leader_w: (m, 4) leader attitude in ECI and (m, 3) its body rate [rad/s].
        states: (m, 26) the raw state vectors (:mod:`formation_env.dynamics.layout`).
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    q: np.ndarray
    w: np.ndarray
    leader_r: np.ndarray
    leader_v: np.ndarray
    leader_q: np.ndarray
    leader_w: np.ndarray
    states: np.ndarray


def _history(value, m, name):
    a = np.zeros(3) if value is None else np.asarray(value, dtype=float)
    if a.shape == (3,):
        a = np.broadcast_to(a, (m - 1, 3))
    if a.shape != (m - 1, 3):
        raise ValueError(
            f"{name} must have shape (3,) or (len(t) - 1, 3) = ({m - 1}, 3), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def trajectory_from_states(t, states, params):
    """Wrap raw states (m, 26) into a :class:`Trajectory` (leader attitude filled in)."""
    prm = params.pack() if isinstance(params, ModelParams) else np.asarray(params)
    prm = np.broadcast_to(prm, (len(states), L.PARAM_SIZE))
    att = leader_attitude(states, prm, leader_kinematics(states, prm))
    return Trajectory(
        t=np.asarray(t, dtype=float),
        p=states[:, L.P],
        v=states[:, L.V],
        q=states[:, L.Q_R],
        w=states[:, L.W_R],
        leader_r=states[:, L.R_L],
        leader_v=states[:, L.V_L],
        leader_q=att["q_il"],
        leader_w=att["w_l"],
        states=states,
    )


def _checked(sol):
    if sol.status < 0:
        raise RuntimeError(f"adaptive integration failed: {sol.message}")
    return sol


def simulate(
    params: ModelParams, x0, t, force=None, torque=None, method="rk4", substeps=2, rtol=1e-11
):
    """Propagate the state ``x0`` (26,) over the times ``t`` (m,) [s].

    Args:
        params: the model (:class:`~formation_env.dynamics.params.ModelParams`).
        x0: initial state (see :func:`~formation_env.dynamics.state.make_state`).
        t: strictly increasing sample times [s]; the input is held constant between samples.
        force: follower force [N], (3,) constant or (m - 1, 3) per interval, in the axes of
            ``params.force_frame``.
        torque: follower torque [N m], (3,) or (m - 1, 3), follower body axes.
        method: ``"rk4"`` (fixed step, ``substeps`` RK4 steps per interval) or ``"adaptive"``
            (scipy DOP853 at relative tolerance ``rtol`` on the translational states and
            ``rtol * ATTITUDE_TOL_FACTOR`` (0.01) on the attitude states, restarted at each
            interval where the input changes, and with drag at each density-band crossing of
            either spacecraft: :func:`~formation_env.dynamics.integrators.solve_adaptive`).
    Returns:
        a :class:`Trajectory`.
    """
    if not isinstance(params, ModelParams):
        raise TypeError(f"params must be a ModelParams, got {type(params).__name__}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 2 or not np.all(np.diff(t) > 0):
        raise ValueError("t must be a 1-D strictly increasing array of at least 2 times")
    if method not in ("rk4", "adaptive"):
        raise ValueError(f"method must be 'rk4' or 'adaptive', got {method!r}")
    m = len(t)
    u = np.concatenate([_history(force, m, "force"), _history(torque, m, "torque")], axis=1)
    prm = params.pack()
    states = np.empty((m, L.STATE_SIZE))
    states[0] = np.asarray(x0, dtype=float).reshape(L.STATE_SIZE)
    constant = np.all(u == u[0])
    if method == "adaptive" and constant:
        sol = _checked(solve_adaptive(states[0], u[0], prm, (t[0], t[-1]), t_eval=t, rtol=rtol))
        states[:] = sol.y.T
    else:
        for k in range(m - 1):
            if method == "rk4":
                states[k + 1] = rk4_step(states[k], u[k], prm, t[k + 1] - t[k], substeps)[0]
            else:
                sol = _checked(solve_adaptive(states[k], u[k], prm, (t[k], t[k + 1]), rtol=rtol))
                states[k + 1] = sol.y[:, -1]
    return trajectory_from_states(t, states, params)


_ORBIT, _TASK = OrbitConfig(), TaskConfig()
#: The seed's formation (section 4, docs/model.md correction 20): perigee radius 6621 km,
#: e = 0.2, i = 10 deg (the defaults of ``scenario.orbit``).
SEED_ORBIT = Elements.from_perigee(
    _ORBIT.perigee_radius, _ORBIT.eccentricity, np.deg2rad(_ORBIT.inclination_deg)
)


def seed_scenario(leader_mode="controlled", nu=0.0, perturbations=None, **param_kwargs):
    """The seed's section-4 scenario: both 100 kg, J = diag(0.06, 0.06, 0.003) kg m^2, drag area
    1 m^2 and C_d = 2.2 (the seed gives none), leader held on LVLH at perigee, the follower 10 m
    behind along-track with the leader's inertial velocity and attitude. Every value is a
    default of the configuration (:mod:`formation_env.config`: the spacecraft, the orbit,
    ``task.start_position``); ``configs/envs/seed.yml`` is the same scenario as an env.

    Returns ``(params, x0)``.
    """
    params = ModelParams(
        leader_mode=leader_mode,
        perturbations=perturbations or Perturbations(),
        **param_kwargs,
    )
    el = Elements(SEED_ORBIT.a, SEED_ORBIT.e, SEED_ORBIT.i, nu=nu)
    x0 = state_from_elements(el, p=list(_TASK.start_position), v=[0.0, 0.0, 0.0])
    x0 = x0.copy()
    x0[L.V] = co_moving_velocity(x0, params.pack())[0]
    # same inertial attitude and rate: q_r = identity, w_r = 0
    return params, x0
