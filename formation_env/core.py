"""The functional core of the Formation6DOF environment: pure, batch-first, no Gymnasium.

Both adapters (:mod:`formation_env.envs.formation` at batch size 1, :mod:`formation_env.envs.vector`
and :mod:`formation_env.envs.sb3` at batch size n) are thin layers over four functions:

* :func:`initial` ``(rng, params, n) -> State`` -- draw n start states (and targets);
* :func:`step` ``(state, action, params) -> Step`` -- one control step of every env: clip and
  scale the action, RK4 with zero-order hold (the physics kernel), then observation, reward and
  its terms, termination and success, all in one compiled call (:func:`advance`, on all
  threads for large batches); :func:`step_into` is the same step into reusable
  :class:`StepBuffers` (the hot path of every adapter, which copies out what it hands out);
* :func:`observation`, :func:`reward` ``-> (reward, terms)``, :func:`terminal` -- the same pass
  exposed piecewise, for analysis and tests.

Nothing is mutated: every call returns new arrays (except :func:`step_into`, which writes the
buffers it is given). The time limit and auto-reset belong to the adapters; the state counts the
steps since the reset (``State.t``, read by the time-to-go features and the fixed arrival time
of the reward). Units are SI except where a name says ``_deg``.

State (:class:`State`), batch n:
    x (n, 26) the physical state (:mod:`formation_env.dynamics.layout`); target (n, 7) p_d [m]
    (LVLH) and q_d (follower body relative to leader body, scalar first); held (n,) int64 the
    consecutive steps inside the success tolerances; delta_v (n,) [m/s] used so far; t (n,)
    int64 the steps since the reset (None reads as 0: the episode clock the time-to-go features
    and the fixed arrival time of the reward read; the adapters' time limit stays theirs).

This module is the Python API and the one place callers import (``core.<name>``); the pieces
live in:

* :mod:`formation_env.params` -- :class:`Params`, :func:`make_params`, :class:`State`,
  :class:`Step`;
* :mod:`formation_env.task.formation` -- the default task: reward terms, termination reasons,
  the observation and record layouts, the coefficient vector :data:`K`, the compiled per-env
  evaluation and observation writer;
* :mod:`formation_env.start` -- the start states (:func:`initial`, :func:`initial_from`,
  :func:`from_physical`, :func:`leader_orbit_states`);
* :mod:`formation_env.stepping` -- the action map and the compiled step;
* :mod:`formation_env.validation` -- the input checks.

Every name is re-exported here, the old private ones (``_prepare_action``, ``_short``, ...)
included.
"""

from __future__ import annotations

import numpy as np

from formation_env import stepping
from formation_env.dynamics import kernel
from formation_env.dynamics import layout as L
from formation_env.params import Params, State, Step, make_params  # noqa: F401 (re-exported)
from formation_env.start import (  # noqa: F401 (re-exported)
    DRAW_SIZE,
    DRAWS,
    from_physical,
    initial,
    initial_from,
    leader_orbit_states,
)
from formation_env.stepping import (  # noqa: F401 (re-exported)
    action_of_input,
    input_of_action,
    prepare_action,
)
from formation_env.task.formation import (  # noqa: F401 (re-exported)
    CLIPPED_FEATURES,
    COEFFICIENTS,
    COLLISION,
    ESCAPE,
    N_TERMS,
    NONFINITE,
    O_E_P,
    O_E_P_FINE,
    O_PHASE,
    O_PHI_FINE,
    O_Q_E,
    O_TARGET_P,
    O_TARGET_Q,
    O_TIME,
    O_V,
    O_V_FINE,
    O_V_GUIDE,
    O_V_GUIDE_FINE,
    O_W_GUIDE,
    O_W_GUIDE_FINE,
    O_W_R,
    O_W_R_FINE,
    OBS_BASE,
    OBS_GUIDANCE,
    OBS_TARGET,
    OBS_TIME,
    OBSERVATION,
    OPTIONAL_GROUPS,
    R_ATT_ERR,
    R_DIST_LEADER,
    R_POS_ERR,
    R_RATE_ERR,
    R_REWARD,
    R_TERMS,
    R_TERMS0,
    R_VEL_ERR,
    REASONS,
    RECORD,
    RECORD_SIZE,
    TERM_NAMES,
    TUMBLING,
    K,
    observation_blocks,
    observation_bounds,
    reason_names,
)
from formation_env.validation import (  # noqa: F401 (re-exported)
    FIELD_OF,
    MAX_POSITION,
    MAX_RATE,
    MAX_SPEED,
    QUAT_TOL,
    STATE_FIELDS,
    check_action,
    check_bool,
    check_count,
    check_options,
    check_seed,
    check_state,
    check_target,
    first,
    is_int,
    nonfinite_action_message,
    norms,
    real_array,
    short,
)

# --- the old private names, kept for their callers ----------------------------------------------
_short, _first, _real_array, _is_int, _norms = short, first, real_array, is_int, norms
_FIELD_OF = FIELD_OF
_prepare_action = prepare_action
_outputs = stepping.outputs


# --- the compiled step ---------------------------------------------------------------------------
#: The compiled step (:func:`formation_env.stepping.advance`: all threads for batches of
#: ``kernel.PARALLEL_MIN_ROWS`` rows or more), arguments ``(X0, A_in, scale, k, P, dt,
#: substeps, T, held0, dv0, t0, c, X, A, obs, rec, ints, flags, dv)``; what :func:`step` and
#: :func:`step_into` call for large batches, looked up here at call time.
advance = stepping.advance
_advance_serial = stepping.advance_serial
_advance_parallel = stepping.advance_parallel


# --- results ------------------------------------------------------------------------------------
def _result(target, x, clipped, obs, rec, ints, flags, dv) -> Step:
    """The :class:`Step` of filled outputs (views of rec, ints and flags)."""
    return Step(State(x, target, ints[1], dv, ints[2]), obs, rec[:, R_REWARD],
                rec[:, R_TERMS0:R_TERMS0 + N_TERMS], flags[0], ints[0], flags[1], rec, clipped)


def _steps(state: State) -> np.ndarray:
    """``state.t``, the steps since the reset (zeros where a State was built without it)."""
    return state.t if state.t is not None else np.zeros(state.x.shape[0], dtype=np.int64)


def _episode(state: State) -> tuple:
    """The :class:`formation_env.stepping.Episode` of ``state``, as the plain tuple the
    compiled step is given (see :mod:`formation_env.stepping`)."""
    return state.target, state.held, state.delta_v, _steps(state)


def _run(x0, x, clipped, state: State, params: Params, first):
    """Evaluate the states x (n, 26) reached from x0 under the applied action ``clipped``
    (``first``: a reset) into a :class:`Step`; x is written in place (non-finite rows)."""
    out = (x, clipped, *stepping.outputs(x0, params.obs_dim)[2:])
    stepping.evaluate(x0, _episode(state), params.coef, first, out)
    return _result(state.target, *out)


def _model_rows(params: Params, x0):
    """params.model as (1 or n, PARAM_SIZE) rows for the n states x0 (one row is shared by
    every env: the kernel reads row 0), else ValueError."""
    model = params.model
    if model.ndim == 1:
        return model[None, :]
    n = x0.shape[0]
    if model.shape[0] not in (1, n):
        raise ValueError(f"params.model must have 1 or {n} rows, got {model.shape[0]}")
    return model


# --- the step -------------------------------------------------------------------------------------
def step(state: State, action, params: Params) -> Step:
    """One control step of every env.

    ``action`` (n, 6) in [-1, 1] (force per axis then torque per axis, in units of the actuator
    limits, through the action map ``sign(a) |a|^k``, k = ``scenario.actuators.action_exponent``);
    finite values outside [-1, 1] are clipped, a non-finite value is a ValueError.
    The force is in the axes of ``scenario.actuators.force_frame``, the torque in body axes.
    """
    x0 = state.x
    n = x0.shape[0]
    a = check_action(action, n)
    model = _model_rows(params, x0)
    out = stepping.outputs(x0, params.obs_dim)
    if advance(x0, a, params.action_scale, params.action_exponent, model, params.dt,
               params.substeps, state.target, state.held, state.delta_v, _steps(state),
               params.coef, *out):
        raise ValueError(nonfinite_action_message(a))
    return _result(state.target, *out)


class StepBuffers:
    """Reusable outputs of :func:`step_into` for n envs: a cheaper :func:`step` for an adapter
    that owns its state and copies what it hands out.

    The :class:`Step` objects are built once (views of the buffers); each :func:`step_into`
    overwrites the buffers of the Step it returns, except the physical state, which alternates
    between two buffers (the step reads one and writes the other). So a returned Step is valid
    until the next :func:`step_into` with these buffers; its ``state`` until the one after.
    A copy (pickle, deepcopy) gets fresh buffers (copied views would no longer share them).

    Args:
        n: batch size; obs_dim: observation length (``Params.obs_dim``).
    """

    def __init__(self, n: int, obs_dim: int):
        self.shape = (n, obs_dim)
        x = np.empty((2, n, L.STATE_SIZE))
        self.x = (x[0], x[1])
        self.out = tuple(stepping.outputs(self.x[0], obs_dim))[1:]  # A, obs, rec, ints, flags, dv
        self.steps = [_result(None, xb, *self.out) for xb in self.x]
        # per output buffer: the last (state, params, compiled step, its arguments after the
        # action, the action's shape) of step_into into it -- the state alternates between two
        # Step objects, so both are reused step after step and only a reset or a new target
        # rebuilds them
        self.calls: list[tuple | None] = [None, None]

    def call(self, state: State, params: Params, b: int) -> tuple:
        """``(state, params, compiled step, its arguments after the action, the action's
        shape)`` of a step from ``state`` into buffer ``b``, built for this state and params
        object (:func:`step_into` reuses it while they stay the same): a small batch calls
        :data:`formation_env.stepping.advance_serial`, a large one :func:`advance` (read here,
        at call time)."""
        x0 = state.x
        rest = (params.action_scale, params.action_exponent, _model_rows(params, x0), params.dt,
                params.substeps, *_episode(state), params.coef, self.x[b], *self.out)
        fn = stepping.advance_serial if x0.shape[0] < kernel.PARALLEL_MIN_ROWS else advance
        c = self.calls[b] = (state, params, fn, rest, (x0.shape[0], 6))
        return c

    def __reduce__(self):
        return StepBuffers, self.shape


#: Action dtypes the compiled step reads as they are (float32 converts to float64 exactly);
#: float32 first: the action spaces' dtype (``in`` tries identity before equality).
_STEP_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def step_into(state: State, action, params: Params, buffers: StepBuffers) -> Step:
    """:func:`step` into ``buffers`` (see :class:`StepBuffers`): the same results bit for bit,
    without allocating. ``state`` may be the state of a Step of these buffers; ``action`` a
    float32 or float64 (n, 6) array is read as it is (float32 values convert exactly), anything
    else goes through :func:`check_action`."""
    x0 = state.x
    b = 1 if x0 is buffers.x[0] else 0
    # the hot path of every adapter: its per-call Python is kept to lookups
    c = buffers.calls[b]
    if c is None or c[0] is not state or c[1] is not params:
        c = buffers.call(state, params, b)
    _, _, fn, rest, shape = c
    a = action
    if not (type(a) is np.ndarray and a.shape == shape and a.dtype in _STEP_DTYPES):
        a = check_action(a, x0.shape[0])
    if fn(x0, a, *rest):
        raise ValueError(nonfinite_action_message(a))
    res = buffers.steps[b]
    if res.state.target is not state.target:  # a new episode's targets: rebuilt once
        res = buffers.steps[b] = res._replace(state=res.state._replace(target=state.target))
    return res


# --- the same pass, piecewise ---------------------------------------------------------------------
def evaluate_initial(state: State, params: Params) -> Step:
    """Observation and reward terms of start states (zero action, no termination reward)."""
    n = state.x.shape[0]
    x = state.x.copy()
    z = np.zeros((n, 6))
    return _run(state.x, x, z, state, params, True)


def observation(state: State, params: Params) -> np.ndarray:
    """The observation (n, obs_dim) float32 of states."""
    return evaluate_initial(state, params).observation


def reward(state: State, action, next_state: State, params: Params):
    """``(reward (n,), terms (n, N_TERMS))`` of the transition state -> next_state under action
    (the termination reward included when next_state is terminal)."""
    n = state.x.shape[0]
    clipped = np.empty((n, 6))
    a = check_action(action, n)
    if prepare_action(a, params.action_scale, params.action_exponent, clipped, np.empty((n, 6))):
        raise ValueError(nonfinite_action_message(a))
    st = State(next_state.x, next_state.target, state.held, state.delta_v, state.t)
    res = _run(state.x, next_state.x.copy(), clipped, st, params, False)
    return res.reward, res.terms


def terminal(state: State, params: Params):
    """``(terminated (n,) bool, reason (n,) int64 bit flags)`` of states."""
    res = evaluate_initial(state, params)
    return res.reason != 0, res.reason


# --- the realistic step (formation_env.realism, formation_env.pipeline) --------------------------
def step_given_input(state: State, applied, U, params: Params, model) -> Step:
    """One control step of every env under the delivered input ``U`` (n, 6) [N, N m] (in the
    axes of ``force_frame`` and body axes), the physics of the (n, PARAM_SIZE) rows ``model``
    (the envs' true parameters); ``applied`` (n, 6) the command in units of the actuator limits
    (:attr:`Step.action`, priced by the reward's effort term and counted in the delta-v). The
    observation is that of the true state (:func:`observe` gives one of another state)."""
    x0 = state.x
    out = stepping.outputs(x0, params.obs_dim)
    out.A[:] = applied
    stepping.advance_given_input(x0, np.ascontiguousarray(U, dtype=np.float64),
                                 (np.ascontiguousarray(model), params.dt, params.substeps),
                                 _episode(state), params.coef, tuple(out))
    return _result(state.target, *out)


def observe(x, target, steps, params: Params) -> np.ndarray:
    """The observation (n, obs_dim) float32 that states ``x`` (n, 26) with targets (n, 7) give
    at ``steps`` (n,) steps since the reset: a measured state's (the reward and termination
    stay the true state's)."""
    obs = np.empty((x.shape[0], params.obs_dim), dtype=np.float32)
    stepping.observe_rows(np.ascontiguousarray(x, dtype=np.float64), np.ascontiguousarray(target),
                          np.ascontiguousarray(steps, dtype=np.int64), params.coef, obs)
    return obs
