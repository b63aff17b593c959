"""The functional core's value types: :class:`Params` (derived once from an EnvConfig by
:func:`make_params`), the batch :class:`State` and what a step returns, :class:`Step`.

Plain NamedTuples of arrays, shared by the start states (:mod:`formation_env.start`), the
checks (:mod:`formation_env.validation`) and the step (:mod:`formation_env.core`); re-exported
by :mod:`formation_env.core`, where callers name them (``core.Params``, ``core.State``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from formation_env.config import EnvConfig
from formation_env.task.formation import coefficients, observation_size


class Params(NamedTuple):
    """Everything :func:`formation_env.core.step` needs, derived once from an
    :class:`EnvConfig`.

    Attributes:
        config: the source configuration.
        model: (PARAM_SIZE,) packed physics parameters (:meth:`ModelParams.pack`).
        coef: packed task, reward and observation constants
            (:data:`formation_env.task.formation.K`).
        action_scale: (6,) the actuator limits [N, N, N, N m, N m, N m] (action 1 maps to them).
        action_exponent: k of the action map ``u = action_scale * sign(a) |a|^k``.
        dt: control step [s]; substeps: RK4 substeps per step.
        obs_dim: observation length (27, plus each optional group present:
            :data:`formation_env.task.formation.OPTIONAL_GROUPS`).
    """

    config: EnvConfig
    model: np.ndarray
    coef: np.ndarray
    action_scale: np.ndarray
    action_exponent: float
    dt: float
    substeps: int
    obs_dim: int


class State(NamedTuple):
    """A batch of n env states (see :mod:`formation_env.core`'s docstring).

    Attributes:
        x: (n, 26) the physical state (:mod:`formation_env.dynamics.layout`).
        target: (n, 7) p_d [m] (LVLH) and q_d (follower body relative to leader body, scalar
            first).
        held: (n,) int64 the consecutive steps inside the success tolerances.
        delta_v: (n,) [m/s] used so far.
        t: (n,) int64 the steps since the reset (None reads as 0).
    """

    x: np.ndarray
    target: np.ndarray
    held: np.ndarray
    delta_v: np.ndarray
    t: np.ndarray | None = None


class Step(NamedTuple):
    """What :func:`formation_env.core.step` returns for a batch of n envs.

    Attributes:
        state: the new :class:`State`.
        observation: (n, obs_dim) float32.
        reward: (n,) float64, the sum of ``terms``.
        terms: (n, N_TERMS) float64, in the order of ``TERM_NAMES``.
        terminated: (n,) bool.
        reason: (n,) int64 bit flags (``REASONS``), 0 when not terminated.
        is_success: (n,) bool: the success tolerances have held for the hold time.
        record: (n, RECORD_SIZE) float64: reward, terms, position error [m], speed |v| [m/s],
            attitude error [deg], rate |w_r| [deg/s], distance to the leader [m].
        action: (n, 6) float64, the command that was applied in units of the actuator limits
            (the action clipped to [-1, 1], then mapped by ``sign(a) |a|^k``).
    """

    state: State
    observation: np.ndarray
    reward: np.ndarray
    terms: np.ndarray
    terminated: np.ndarray
    reason: np.ndarray
    is_success: np.ndarray
    record: np.ndarray
    action: np.ndarray


def make_params(config: EnvConfig) -> Params:
    """Derive :class:`Params` from a validated :class:`EnvConfig`."""
    sc = config.scenario
    model = sc.model_params().pack()
    act = sc.actuators
    scale = np.array([act.max_force] * 3 + [act.max_torque] * 3)
    return Params(config, model, coefficients(config), scale, float(act.action_exponent),
                  float(sc.dt), int(sc.substeps), observation_size(config))
