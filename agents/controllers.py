"""Model-based baselines on the 6-DOF Euler-Lagrange model, with SB3's ``predict`` signature.

Both controllers compute the input from the Euler-Lagrange terms of the physics core,

    M x2_dot + C x2 + D [p; 0] + n = U + W,       x1 = [p; q_r],  x2 = [v; w_r],

(:func:`formation_env.dynamics.model.system_matrices`) and saturate it at the actuator limits
(the env's ``action_scale``), returning the env's normalised action in [-1, 1] (through the
inverse of the env's action map ``sign(a) |a|^k``):

* :class:`PDPlusController` -- PD+ (computed torque) with *saturated* outer loops: the
  position error commands a velocity ``v_c = -sat(k_p e_p, v_max)``, the attitude error a rate
  ``w_c = -sat(k_q theta_e, w_max)`` (the reward's guidance law,
  :func:`formation_env.task.guidance.guidance_command`, its gains by default), and the inner
  loop sets ``x2_dot = -k_v (x2 - x2_c)`` through the model
  (``U = M x2_dot + C x2 + D [p; 0] + n - W``). Capping the commanded rate matters
  about z, whose inertia (0.003 kg m^2) is 20 times smaller than about x and y.
* :class:`SlidingSurfaceController` -- Slotine-Li: reference velocity ``x2_r = -sat(Lambda e)``,
  sliding variable ``s = x2 - x2_r`` and ``U = M x2_r_dot + C x2_r + D [p; 0] + n - W - K s``
  (``K = k_s M``), with an optional boundary-layer term ``- k_robust M sat(s / phi)``.

The controllers need the *physical* state, which the observation does not carry exactly:
construct one with the env it controls (a ``gymnasium.Env``, a Gymnasium ``VectorEnv`` or an
SB3 ``VecEnv``, wrappers allowed) and it reads the env's public model interface,
``env.unwrapped.plant`` (:class:`~formation_env.envs.spec.Plant`: state, target, packed physics
parameters, actuator limits and action map), at every ``predict`` call (:class:`PlantSource`);
the ``observation`` argument only fixes the output's shape. In ``scenario="realistic"`` that
plant carries the measured state (navigation errors, delay) and the nominal model (not the
per-episode dispersed follower), so the controllers fly on what a flight controller knows. The
math is batched over the envs of a vector env::

    env = gym.make("Formation6DOF-v0")
    ctrl = PDPlusController(env)
    obs, info = env.reset(seed=0)
    action, _ = ctrl.predict(obs)
"""

from __future__ import annotations

import numpy as np

from formation_env.config import RewardConfig
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_conj, quat_mul, quat_to_dcm, quat_to_rotvec
from formation_env.dynamics.model import system_matrices
from formation_env.envs.spec import Plant
from formation_env.task.guidance import guidance_command

__all__ = ["ModelBasedController", "PDPlusController", "Plant", "PlantSource",
           "SlidingSurfaceController"]

#: The env's default guidance field (``reward.guidance_*``): the PD+ outer loops' defaults.
_GUIDANCE = RewardConfig()


def _mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


def sat_norm(z, limit):
    """``z`` scaled down to norm ``limit`` where it is longer (direction kept). ``(n, 3)``."""
    norm = np.linalg.norm(z, axis=-1, keepdims=True)
    return z * np.minimum(1.0, limit / np.maximum(norm, 1e-300))


def sat_norm_rate(z, z_dot, limit):
    """d/dt of :func:`sat_norm` ``(z)`` given ``z_dot``. ``(n, 3)``."""
    norm = np.linalg.norm(z, axis=-1, keepdims=True)
    inside = norm <= limit
    unit = z / np.maximum(norm, 1e-300)
    radial = np.sum(unit * z_dot, -1, keepdims=True) * unit
    return np.where(inside, z_dot, limit / np.maximum(norm, 1e-300) * (z_dot - radial))


class PlantSource:
    """Where a controller reads its :class:`~formation_env.envs.spec.Plant`: the Formation
    adapters' ``env.unwrapped.plant`` (single env, Gymnasium vector env, SB3 VecEnv; wrappers
    allowed), or -- for an SB3 ``DummyVecEnv`` / ``SubprocVecEnv`` of single Formation envs --
    their plants stacked. ``spec`` is the envs' :class:`~formation_env.envs.spec.AdapterSpec`
    (configuration, time limit), readable before the first reset; calling the source returns the
    current plant. TypeError for an env that is not a Formation env."""

    def __init__(self, env):
        base = env.unwrapped
        if isinstance(getattr(type(base), "plant", None), property):
            self.spec = base.adapter_spec
            self._read = lambda: base.plant
        elif hasattr(env, "get_attr") and hasattr(env, "env_method"):  # an SB3 VecEnv of envs
            try:
                self.spec = env.get_attr("adapter_spec", [0])[0]
            except AttributeError:
                raise TypeError(f"{type(env).__name__}'s envs are not Formation envs") from None
            self._read = lambda: Plant.stack(env.get_attr("plant"))
        else:
            raise TypeError(f"{type(env).__name__} is not a Formation env (it has no plant)")

    def __call__(self) -> Plant:
        return self._read()


class ModelBasedController:
    """Shared plumbing: plant reading, model terms, saturation, the predict signature. The base
    of the controllers here and of :class:`agents.mpc.MPCController`: a subclass defines
    :meth:`input`."""

    def __init__(self, env, compensate_perturbations: bool = True):
        self.env = env
        self.plant = PlantSource(env)
        self.compensate_perturbations = compensate_perturbations

    # --- SB3 policy interface -------------------------------------------------------------
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(action, state)`` as SB3 policies return it; ``observation`` gives the shape only
        (the controller reads the physical state from its env)."""
        action = self.action(self.plant()).astype(np.float32)
        if isinstance(observation, dict):  # a goal env's Dict observation
            observation = observation.get("observation")
        if observation is not None and np.ndim(observation) == 1:
            action = action[0]
        return action, state

    def reset(self):
        """No internal state; present for symmetry with recurrent policies."""

    # --- the control law -------------------------------------------------------------------
    def input(self, plant: Plant) -> np.ndarray:
        """The unsaturated input U (n, 6): force [N] (LVLH) and torque [N m] (follower body)."""
        raise NotImplementedError

    def action(self, plant: Plant) -> np.ndarray:
        """The normalised, saturated action (n, 6) for the env's action space."""
        u = self.input(plant)
        body = plant.packed_model[:, L.FORCE_FRAME] == L.FORCE_FRAMES.index("body")
        if np.any(body):
            # the model's force is in LVLH axes; the actuator's are the follower's body axes
            R = self._terms["att"]["R_l_lb"] @ quat_to_dcm(plant.state[:, L.Q_R])
            f_body = np.einsum("nji,nj->ni", R, u[:, :3])
            u[:, :3] = np.where(body[:, None], f_body, u[:, :3])
        return plant.action_of(u)

    def _model(self, plant: Plant):
        zero = np.zeros((plant.state.shape[0], 6))
        terms = system_matrices(plant.state, zero, plant.packed_model)
        self._terms = terms
        x = plant.state
        p, v, q, w = x[:, L.P], x[:, L.V], x[:, L.Q_R], x[:, L.W_R]
        q_e = quat_mul(quat_conj(plant.target_q), q)
        q_e = np.where(q_e[:, :1] < 0, -q_e, q_e)
        W = terms["W"] if self.compensate_perturbations else np.zeros_like(terms["W"])
        bias = _mv(terms["D"][:, :, :3], p) + terms["n"] - W  # D [p; 0] + n - W
        return terms, p - plant.target_p, v, q_e, w, bias


class PDPlusController(ModelBasedController):
    """PD+ with saturated velocity and rate commands and model feedforward (see module doc).

    Args:
        env: the env (or vector env) to control; its physical state is read at each call.
        k_p: position gain [1/s]: commanded velocity per metre of error.
        v_max: cap on the commanded relative speed [m/s].
        k_q: attitude gain [1/s]: commanded rate per radian of error.
        w_max: cap on the commanded relative rate [rad/s].
        k_v, k_w: inner-loop velocity and rate gains [1/s] (times M gives the force / torque).
        compensate_perturbations: feed the model's perturbation W forward as well.
    """

    def __init__(
        self,
        env,
        k_p: float = _GUIDANCE.guidance_position_gain,
        v_max: float = _GUIDANCE.guidance_max_speed,
        k_q: float = _GUIDANCE.guidance_attitude_gain,
        w_max: float = _GUIDANCE.guidance_max_rate,
        k_v: float = 0.3,
        k_w: float = 0.4,
        compensate_perturbations: bool = True,
    ):
        super().__init__(env, compensate_perturbations)
        self.k_p, self.v_max, self.k_q, self.w_max = k_p, v_max, k_q, w_max
        self.k_v, self.k_w = k_v, k_w

    def input(self, plant: Plant) -> np.ndarray:
        terms, e_p, v, q_e, w, bias = self._model(plant)
        # the guidance law of the env's reward (formation_env.task.guidance)
        v_c = guidance_command(e_p, self.k_p, self.v_max)
        w_c = guidance_command(quat_to_rotvec(q_e), self.k_q, self.w_max)
        x2 = np.concatenate([v, w], -1)
        x2_dot = np.concatenate([-self.k_v * (v - v_c), -self.k_w * (w - w_c)], -1)
        return _mv(terms["M"], x2_dot) + _mv(terms["C"], x2) + bias


class SlidingSurfaceController(ModelBasedController):
    """Slotine-Li sliding-surface controller with saturated reference velocities.

    Args:
        env: the env (or vector env) to control; its physical state is read at each call.
        lam_p: translational surface slope [1/s]; v_max caps the reference speed [m/s].
        lam_q: rotational surface slope [1/s]; w_max caps the reference rate [rad/s].
        k_s: gain on the sliding variable [1/s] (K = k_s M).
        k_robust: boundary-layer switching gain [1/s^2 per unit of sat(s / phi)] (0: off);
            phi_v [m/s] and phi_w [rad/s] are the layer widths.
        compensate_perturbations: feed the model's perturbation W forward as well.
    """

    def __init__(
        self,
        env,
        lam_p: float = 0.04,
        v_max: float = 0.3,
        lam_q: float = 0.08,
        w_max: float = 0.03,
        k_s: float = 0.3,
        k_robust: float = 0.0,
        phi_v: float = 0.01,
        phi_w: float = 0.002,
        compensate_perturbations: bool = True,
    ):
        super().__init__(env, compensate_perturbations)
        self.lam_p, self.v_max, self.lam_q, self.w_max = lam_p, v_max, lam_q, w_max
        self.k_s, self.k_robust, self.phi_v, self.phi_w = k_s, k_robust, phi_v, phi_w

    def input(self, plant: Plant) -> np.ndarray:
        terms, e_p, v, q_e, w, bias = self._model(plant)
        eta, eps = q_e[:, :1], q_e[:, 1:]
        theta = 2.0 * eps  # q_e has eta >= 0: a sin-like attitude error
        theta_dot = eta * w + np.cross(eps, w)  # d/dt (2 eps) = (eta I + S(eps)) w
        v_r = -sat_norm(self.lam_p * e_p, self.v_max)
        a_r = -sat_norm_rate(self.lam_p * e_p, self.lam_p * v, self.v_max)
        w_r = -sat_norm(self.lam_q * theta, self.w_max)
        alpha_r = -sat_norm_rate(self.lam_q * theta, self.lam_q * theta_dot, self.w_max)
        x2_r = np.concatenate([v_r, w_r], -1)
        s = np.concatenate([v - v_r, w - w_r], -1)
        M = terms["M"]
        u = _mv(M, np.concatenate([a_r, alpha_r], -1)) + _mv(terms["C"], x2_r) + bias
        u -= self.k_s * _mv(M, s)
        if self.k_robust > 0:
            phi = np.array([self.phi_v] * 3 + [self.phi_w] * 3)
            u -= self.k_robust * _mv(M, np.clip(s / phi, -1.0, 1.0))
        return u
