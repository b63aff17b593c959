"""The classical baseline of the docking task: a corridor-following velocity tracker on the
moving port, with the port's motion fed forward, and a PD+ attitude tracker of the target.

:class:`DockingController` flies the guidance field of
:mod:`formation_env.task.docking_terms` (the field the reward prices): the commanded
acceleration of the port offset, seen from a frame turning with sigma times the target's
rotation, is ``-k_v (v - v_c)``; the thrust adds what that frame's rotation takes
(``sigma (2 w x v + w x (w x c) + w_dot x c)``, w the target's rotation relative to LVLH, c the
chaser's centre of mass from the target's: the point the thrust moves) and is turned into
chaser body axes (the thrusters). The torque is PD+ on the attitude
error from the docked attitude, with the target's angular acceleration and the gyroscopic term
fed forward. It reads the physical state from its env's batch (the single env, the vector env
or the SB3 VecEnv: all expose ``.batch``), as the formation task's model-based controllers do.
"""

from __future__ import annotations

import numpy as np

from formation_env.dynamics import layout as L
from formation_env.stepping import action_of_input
from formation_env.task import docking as T
from formation_env.task import docking_terms as DT


def batch_of(env):
    """The :class:`~formation_env.dock.batch.DockBatch` behind a docking env (a single env,
    the vector env or the SB3 VecEnv, through Gymnasium wrappers and SB3 VecEnv wrappers), or
    ValueError."""
    seen = env
    while env is not None:
        b = getattr(env, "batch", None)
        if b is not None:
            return b
        inner = getattr(env, "venv", None) or getattr(env, "env", None)
        env = inner if inner is not env else None
    raise ValueError(f"the docking controllers fly FormationDock6DOF-v0 envs (a docking "
                     f"batch), got {type(seen).__name__} (pass --env FormationDock6DOF-v0)")


def _inertia(values) -> np.ndarray:
    J = np.asarray(values, dtype=float)
    return np.diag(J) if J.ndim == 1 else J


class DockingController:
    """Corridor-following velocity tracking and PD+ attitude tracking (see the module
    docstring).

    Args:
        env: a docking env (single, vector or SB3 VecEnv).
        velocity_gain: k_v [1/s] of the velocity loop.
        attitude_frequency: natural frequency [rad/s] of the attitude loop (critically damped).
    """

    def __init__(self, env, velocity_gain: float = 0.2, attitude_frequency: float = 0.1):
        batch_of(env)  # a docking env, or ValueError now
        self.env = env
        self.k_v = float(velocity_gain)
        self.w_n = float(attitude_frequency)

    def reset(self):
        """No internal state."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(action, state)`` as SB3 policies return it (``observation`` gives the shape
        only: the controller reads the state of its env's batch)."""
        action = self.action(batch_of(self.env)).astype(np.float32)
        if np.ndim(observation) == 1:
            action = action[0]
        return action, state

    def action(self, batch) -> np.ndarray:
        """The actions (n, 6) of every env of ``batch``."""
        dp = batch.dp
        u = self.input(batch.x, batch.port_state(), dp)
        return action_of_input(u, dp.scale, dp.k)

    def input(self, x, ps: T.PortState, dp) -> np.ndarray:
        """The input U (n, 6): force [N] in chaser body axes, torque [N m]."""
        cfg = dp.config
        g = dp.geometry
        gd = DT.guidance(ps, g, cfg.reward)
        w, wdot_b, w_l = self._target_rates(x, ps, dp)
        sig = gd.sigma[:, None]
        # the thrust moves the chaser's centre of mass: the frame's terms act on its position
        # from the target's centre of mass (the port offset plus the two port lever arms)
        c = ps.delta + g.r_t - T.mv(ps.R_r, g.r_c)
        frame = sig * (2.0 * T.cross(w, ps.dvel) + T.cross(w, T.cross(w, c))
                       + T.cross(wdot_b, c))
        a_b = -self.k_v * gd.e_v + frame
        f_c = T.mtv(ps.R_r, a_b) * dp.mass
        return np.concatenate([f_c, self._torque(ps, w_l, wdot_b, dp)], -1)

    def _target_rates(self, x, ps, dp):
        """w_bl, its rate of change (the target's torque-free Euler equation; zero for a held
        or inertial target, neglecting the LVLH frame's own slow change) and the target's
        inertial rate w_l (n, 3), target body axes."""
        n = x.shape[0]
        mode = dp.config.docking.target_attitude
        if mode == "tumbling":
            J = _inertia(dp.config.scenario.leader.inertia)
            w_l = x[:, L.W_L]
            h = w_l @ J.T
            wdot = -T.cross(w_l, h) @ np.linalg.inv(J).T
        else:  # held on LVLH: it turns with the LVLH frame; inertial: it does not turn
            wdot = np.zeros((n, 3))
            w_l = (T.lvlh_rate_of(x, np.repeat(dp.model, n, 0)) if mode == "lvlh"
                   else np.zeros((n, 3)))
        return ps.w_bl, wdot, w_l

    def _torque(self, ps, w_l, wdot_l, dp):
        """PD+ on the attitude error: tau = w_f x J w_f + J (R_r^T wdot_l - w_r x R_r^T w_l
        - 2 w_n w_r - w_n^2 phi)."""
        J = _inertia(dp.config.scenario.follower.inertia)
        wl_f = T.mtv(ps.R_r, w_l)
        w_f = ps.w_r + wl_f
        alpha = (T.mtv(ps.R_r, wdot_l) - T.cross(ps.w_r, wl_f) - 2.0 * self.w_n * ps.w_r
                 - self.w_n ** 2 * ps.phi)
        return T.cross(w_f, w_f @ J.T) + alpha @ J.T
