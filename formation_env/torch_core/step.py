"""The torch core's step: the action map, the actuators' deterministic rounding, RK4 and the
task's evaluation of every env, all on the device (no host round-trip unless the action check
is asked for) -- the torch counterpart of :func:`formation_env.core.step`.

* :class:`TorchState` -- a batch of n envs' states, feature-major: x (26, n), target (7, n),
  held, delta_v, t (n,);
* :func:`state_of` / :func:`numpy_state` -- from and to a :class:`formation_env.core.State`;
* :func:`step` ``(state, action, params) -> TorchStep`` -- one control step;
  :func:`evaluate_initial` -- the Step of start states (zero action, no termination reward);
* :func:`prepare_action` -- the action map ``sign(a) |a|^k`` of actions (n, 6) in [-1, 1].

A non-finite action is refused with a ValueError when ``check_actions`` is True (which reads
the device once per step); unchecked (the default), it reaches the physics, the state turns
non-finite, the step restores the state before it and ends the env with reason ``nonfinite``
(its reward is not finite either).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from formation_env import core
from formation_env.dynamics import layout as L
from formation_env.torch_core import dynamics, task
from formation_env.torch_core.algebra import sqrt
from formation_env.torch_core.params import TorchParams
from formation_env.validation import nonfinite_action_message

_QR = L.Q_R.start


class TorchState(NamedTuple):
    """n envs' states on the device: x (26, n) [SI] (row j the state entry j of
    :mod:`formation_env.dynamics.layout`); target (7, n) p_d [m], q_d; held (n,) int64;
    delta_v (n,) [m/s]; t (n,) int64 the steps since the reset; shown (26, n) the newest
    measurement of x (x itself in the ideal pipeline; the next step's observation shows it
    under ``navigation.delay``)."""

    x: torch.Tensor
    target: torch.Tensor
    held: torch.Tensor
    delta_v: torch.Tensor
    t: torch.Tensor
    shown: torch.Tensor


class TorchStep(NamedTuple):
    """What :func:`step` returns, the fields of :class:`formation_env.core.Step` (env-major:
    observation (n, obs_dim) float32, reward (n,), terms (n, N_TERMS), terminated, reason,
    is_success (n,), record (n, RECORD_SIZE), action (n, 6) the applied command), on the
    device."""

    state: TorchState
    observation: torch.Tensor
    reward: torch.Tensor
    terms: torch.Tensor
    terminated: torch.Tensor
    reason: torch.Tensor
    is_success: torch.Tensor
    record: torch.Tensor
    action: torch.Tensor


def measured(x, pr: TorchParams):
    """The state x (26, n) as the navigation measures it with every error 0 (the realistic
    pipeline's ``realism.measure``: q_r (x) (1, 0, 0, 0), renormalised); x itself when the
    pipeline is the ideal one."""
    if not pr.measured:
        return x
    q = x[_QR:_QR + 4]
    nq = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return torch.cat([x[:_QR], q / nq, x[_QR + 4:]])


def state_of(st: core.State, pr: TorchParams) -> TorchState:
    """The :class:`TorchState` of a numpy :class:`formation_env.core.State` (copied to the
    device)."""
    n = st.x.shape[0]

    def dev(a, dtype=pr.dtype):
        return torch.as_tensor(np.asarray(a), device=pr.device).to(dtype)

    t = st.t if st.t is not None else np.zeros(n, dtype=np.int64)
    x = dev(st.x).T.contiguous()
    return TorchState(x, dev(st.target).T.contiguous(), dev(st.held, torch.int64),
                      dev(st.delta_v), dev(t, torch.int64), measured(x, pr))


def numpy_state(st: TorchState) -> core.State:
    """The numpy :class:`formation_env.core.State` (float64) of a :class:`TorchState`."""
    def host(a):
        return a.detach().cpu().numpy()
    return core.State(host(st.x.T).astype(np.float64), host(st.target.T).astype(np.float64),
                      host(st.held), host(st.delta_v).astype(np.float64), host(st.t))


def prepare_action(action, pr: TorchParams, n: int, check: bool = False):
    """The applied command (6, n) in units of the limits: the action (n, 6) clipped to
    [-1, 1], mapped by ``sign(a) |a|^k``, then (``actuators.pulse_width`` > 0) the force axes
    rounded to whole pulses (:func:`formation_env.realism.actuate` without its random errors).
    ``action``: a floating tensor on the core's device, or anything numpy reads (copied there)."""
    if not torch.is_tensor(action):
        action = torch.as_tensor(np.asarray(action, dtype=np.float64), device=pr.device)
    if tuple(action.shape) != (n, 6):
        raise ValueError(f"action must have shape ({n}, 6), got {tuple(action.shape)}")
    if action.device != pr.device or not action.is_floating_point():
        raise ValueError(f"action must be a floating tensor on {pr.device}, got "
                         f"{action.dtype} on {action.device}")
    a = action.to(dtype=pr.dtype).T
    if check and not bool(torch.isfinite(a).all()):
        raise ValueError(nonfinite_action_message(action.detach().cpu().numpy()))
    a = torch.clamp(a, -1.0, 1.0)
    if pr.k != 1.0:
        a = torch.copysign(a.abs() ** pr.k, a)
    if pr.pulses > 0.0:
        f = a[0:3]
        f = torch.copysign(torch.clamp(torch.round(f.abs() * pr.pulses), max=pr.max_pulses)
                           / pr.pulses, f)
        a = torch.cat([f, a[3:6]])
    return a


def _result(ev: task.Evaluation, target, a, pr: TorchParams, obs_x, latest) -> TorchStep:
    """The TorchStep of an evaluation whose observation shows the state obs_x (26, n) and whose
    state keeps ``latest`` (the newest measurement) as ``shown``."""
    rec = ev.rec
    state = TorchState(ev.x, target, ev.held, ev.delta_v, ev.steps, latest)
    obs = ev.obs if obs_x is ev.x else task.observe(obs_x, target, ev.steps, pr.c)
    terms = rec[:, core.R_TERMS0:core.R_TERMS0 + core.N_TERMS]
    return TorchStep(state, obs, rec[:, core.R_REWARD], terms, ev.reason != 0, ev.reason,
                     ev.success, rec, a.T)


def step(state: TorchState, action, pr: TorchParams, check_actions: bool = False) -> TorchStep:
    """One control step of every env from ``state`` under ``action`` (n, 6) in [-1, 1] (see
    :func:`prepare_action`): the same pipeline as :func:`formation_env.core.step` (and as the
    realistic pipeline with every random error 0). Under ``navigation.delay`` the observation
    shows ``state.shown``, the measurement of the step before."""
    a = prepare_action(action, pr, state.x.shape[1], check_actions)
    u = a * pr.scale
    x = dynamics.rk4(state.x, u, pr, pr.dt / pr.substeps, pr.substeps)
    ev = task.evaluate(state.x, x, a, state.target, state.held, state.delta_v, state.t, pr.c,
                       False)
    m = measured(ev.x, pr)
    return _result(ev, state.target, a, pr, state.shown if pr.delay else m, m)


def evaluate_initial(state: TorchState, pr: TorchParams) -> TorchStep:
    """The Step of start states (zero action, counters zeroed, no termination reward): what a
    reset returns (:func:`formation_env.core.evaluate_initial`)."""
    n = state.x.shape[1]
    z = torch.zeros((6, n), device=pr.device, dtype=pr.dtype)
    ev = task.evaluate(state.x, state.x, z, state.target, state.held, state.delta_v, state.t,
                       pr.c, True)
    m = measured(ev.x, pr)
    return _result(ev, state.target, z, pr, m, m)
