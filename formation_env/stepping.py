"""The compiled step of the functional core: the action map, RK4 and the task's evaluation of
every env, in one numba call.

* the action map (:func:`prepare_action` inside the compiled step; :func:`input_of_action` and
  its inverse :func:`action_of_input` for code outside it);
* :func:`advance` -- one control step of every env (:data:`advance_serial` on the calling
  thread, :data:`advance_parallel` over all threads for large batches: the same bits);
* :data:`advance_given_input` -- the same under a given input (an imperfect actuator's);
* :data:`evaluate` -- the evaluation alone (a reset's start states, a given transition);
* :data:`observe_rows` -- the observation alone (of a measured state).

The compiled functions take their arrays grouped (:class:`ActionMap`, :class:`Physics`,
:class:`Episode`, :class:`Outputs`) and read them by field name. From Python, pass the groups
as plain tuples in field order: numba types a tuple argument from its C fingerprint, but a
NamedTuple argument through Python code at every call (measured: about 0.5 us per array field,
several us for the step's 13 grouped arrays; as plain tuples they cost about 0.4 us per call
more than flat arguments, so the step itself, :data:`advance_serial` and
:data:`advance_parallel`, the hot path's one entry, takes its arrays flat and builds the
records inside). Each entry function names the fields of what it is given (``Outputs(*out)``
in compiled code costs nothing), so a NamedTuple is accepted too. Per row,
compiled code reads no NamedTuple array field (each read costs numba a reference count): the
batch loops unpack the groups once.

The task's per-env evaluation and observation writer are :mod:`formation_env.task.formation`'s,
inlined here; RK4 is :func:`formation_env.dynamics.kernel.rk4_row` (an edit of either
recompiles the step: :mod:`formation_env.dynamics.compile_cache` keys the cache entries on all
the package's numba sources). :mod:`formation_env.core` is the Python API over these.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from formation_env.dynamics import kernel
from formation_env.task.formation import RECORD_SIZE, Counters, evaluate_one, observe_one


class ActionMap(NamedTuple):
    """The action map ``u = scale * sign(a) |a|^k``: scale (6,) the actuator limits [N, N m],
    k the exponent."""

    scale: np.ndarray
    k: float


class Physics(NamedTuple):
    """The physics of a step: P (1 or n, PARAM_SIZE) packed model rows (row 0 shared by every
    env when there is one), dt the control step [s], substeps the RK4 substeps per step."""

    P: np.ndarray
    dt: float
    substeps: int


class Episode(NamedTuple):
    """What a step reads of each env's episode: target (n, 7) [p_d, q_d], and the counters
    before the step: held (n,) int64 steps inside the tolerances, delta_v (n,) [m/s], t (n,)
    int64 steps since the reset."""

    target: np.ndarray
    held: np.ndarray
    delta_v: np.ndarray
    t: np.ndarray


class Outputs(NamedTuple):
    """What a step writes, n envs: X (n, 26) the states after it; A (n, 6) the applied command
    (units of the limits); obs (n, obs_dim) float32; rec (n, RECORD_SIZE); ints (3, n) int64
    rows reason, held, steps since the reset; flags (2, n) bool rows terminated, success; dv (n,)
    the delta-v so far [m/s]."""

    X: np.ndarray
    A: np.ndarray
    obs: np.ndarray
    rec: np.ndarray
    ints: np.ndarray
    flags: np.ndarray
    dv: np.ndarray


def outputs(x0, obs_dim) -> Outputs:
    """Fresh :class:`Outputs` of a step of the n states x0 (n, 26)."""
    n = x0.shape[0]
    return Outputs(np.empty_like(x0), np.empty((n, 6)), np.empty((n, obs_dim), dtype=np.float32),
                   np.empty((n, RECORD_SIZE)), np.empty((3, n), dtype=np.int64),
                   np.empty((2, n), dtype=np.bool_), np.empty(n))


# --- the action map -------------------------------------------------------------------------------
def input_of_action(action, scale, k: float) -> np.ndarray:
    """The action map: the input U [N, N m] of actions (..., 6) in [-1, 1] (clipped to it),
    ``U = scale * sign(a) |a|^k`` with ``scale`` (6,) the actuator limits -- what
    :func:`prepare_action` computes inside the compiled step, for code outside it."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    return scale * (a if k == 1.0 else np.sign(a) * np.abs(a) ** k)


def action_of_input(u, scale, k: float) -> np.ndarray:
    """The inverse of :func:`input_of_action`: the action (..., 6) in [-1, 1] that applies the
    input u [N, N m] (saturated at the actuator limits ``scale``). Controllers and
    open-loop replays go through it, so none re-derives the limits or the exponent."""
    frac = np.clip(np.asarray(u, dtype=float) / scale, -1.0, 1.0)
    return frac if k == 1.0 else np.sign(frac) * np.abs(frac) ** (1.0 / k)


@njit(cache=True)
def prepare_action(A, scale, k, clipped, U):
    """Clip A (n, 6) to [-1, 1], map by ``sign(a) |a|^k`` into ``clipped`` (the applied fraction
    of the limits) and scale into U; return the non-finite count."""
    bad = 0
    for i in range(A.shape[0]):
        for j in range(6):
            a = A[i, j]
            if not np.isfinite(a):
                bad += 1
                a = 0.0
            elif a > 1.0:
                a = 1.0
            elif a < -1.0:
                a = -1.0
            if k != 1.0:
                a = math.copysign(abs(a) ** k, a)
            clipped[i, j] = a
            U[i, j] = a * scale[j]
    return bad


# --- the evaluation -------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _finish_rows(X0, ep, c, first, out, lo, hi):
    """Evaluate envs lo..hi-1 (:func:`formation_env.task.formation.evaluate_one`) into their
    rows and columns of ``out``. The fields are read once here, not per row: reading an array
    field of a NamedTuple costs numba a reference count."""
    T, held, delta_v, t = ep
    X, A, obs, rec, ints, flags, dv = out
    for i in range(lo, hi):
        code, ok, h, dvi, steps = evaluate_one(X0, X[i], A, T, i,
                                               Counters(held[i], delta_v[i], t[i]), c, first,
                                               obs[i], rec[i])
        ints[0, i] = code
        ints[1, i] = h
        ints[2, i] = steps
        flags[0, i] = code != 0
        flags[1, i] = ok
        dv[i] = dvi


@njit(cache=True)
def evaluate(X0, ep, c, first, out):
    """Post-step evaluation of each env, in place on the outputs.

    X0 (n, 26) the states before the step; ``out`` (:class:`Outputs`) holds in X the states
    after it (a non-finite row is replaced by its X0 row) and in A the clipped action, and
    receives obs, rec, ints, flags and dv; ``ep`` (:class:`Episode`) the targets and the
    previous counters; c the coefficient vector; ``first`` marks a reset (no termination
    reward, counters zeroed).
    """
    _finish_rows(X0, Episode(*ep), c, first, Outputs(*out), 0, X0.shape[0])


# --- the step -------------------------------------------------------------------------------------
#: Rows per parallel chunk (each chunk allocates its work rows once).
_CHUNK = 16


@njit(cache=True, inline="always")
def _rk4_rows(X0, U, P, h, substeps, X, lo, hi):
    """RK4 of rows lo..hi-1 from X0 into X under the inputs U (n, 6) [N, N m], P the model
    rows, h the substep [s] (:func:`kernel.rk4_row`; its work array allocated once)."""
    w = np.empty((kernel.WORK_ROWS, X0.shape[1]))
    for i in range(lo, hi):
        kernel.rk4_row(X0, U, P, i, h, substeps, X, w)


@njit(cache=True)
def _finish_chunk(X0, ep, c, first, out, lo, hi):
    """:func:`_finish_rows` of rows lo..hi-1 after their RK4 (at most :data:`_CHUNK` rows:
    evaluated while their states are still in cache). Not inlined where it is called in
    parallel: there numba's parallel lowering drops the writes of inlined code through a
    NamedTuple's array fields (numba 0.68), and its array analysis trips on the evaluation's
    tuple code; the RK4 before it takes plain arrays and is inlined."""
    _finish_rows(X0, ep, c, first, out, lo, hi)


def _advance_of(parallel: bool, name: str):
    """The compiled step, on the calling thread (``parallel`` False) or with its chunks of rows
    over all threads (True; rows are independent: the same results bit for bit): one body,
    compiled twice. Each variant is its own function object with its own name (``name``: the
    file of its on-disk cache) and closure cell (``chunks``: range or prange, in the cache's
    index key), so the two never share a cache entry."""
    chunks = prange if parallel else range

    def advance_(X0, A_in, scale, k, P, dt, substeps, T, held0, dv0, t0, c, X, A, obs, rec,
                 ints, flags, dv):
        # The one compiled function with a flat argument list: the Python boundary of the hot
        # path, where numba types every argument at every call and a tuple argument costs
        # more than its fields passed flat (about 0.35 us per step, 7 % of a one-env step);
        # the records are built here, for free. One assignment each: numba's parallel
        # lowering finds a NamedTuple's class from the call that defines it.
        act = ActionMap(scale, k)
        phys = Physics(P, dt, substeps)
        ep = Episode(T, held0, dv0, t0)
        out = Outputs(X, A, obs, rec, ints, flags, dv)
        n = X0.shape[0]
        U = np.empty((n, 6))
        bad = prepare_action(A_in, act.scale, act.k, out.A, U)
        if bad:
            return bad
        P, X, substeps = phys.P, out.X, phys.substeps
        h = phys.dt / substeps
        for ch in chunks((n + _CHUNK - 1) // _CHUNK):
            lo, hi = ch * _CHUNK, min(n, (ch + 1) * _CHUNK)
            _rk4_rows(X0, U, P, h, substeps, X, lo, hi)
            _finish_chunk(X0, ep, c, False, out, lo, hi)
        return 0

    advance_.__name__ = advance_.__qualname__ = name
    advance_.__doc__ = (
        "One control step of every env" + (" (chunks of rows over all threads)" if parallel
                                           else " on the calling thread")
        + ": the action map (:class:`ActionMap` scale, k) of ``A_in`` (n, 6) into A "
        "(:func:`prepare_action`), RK4 (:class:`Physics` P, dt, substeps; "
        ":func:`kernel.rk4_batch`'s rows) from X0 (n, 26) into X and :func:`evaluate`'s rows "
        "(:class:`Episode` T, held0, dv0, t0; coefficients c) into the rest of the "
        ":class:`Outputs` (X, A, obs, rec, ints, flags, dv), in one compiled call, its "
        "arguments flat (the records are built inside). Returns the count of non-finite "
        "action entries (> 0: nothing stepped, the outputs are garbage).")
    return njit(cache=True, parallel=parallel)(advance_)


advance_serial = _advance_of(False, "advance_serial")
advance_parallel = _advance_of(True, "advance_parallel")


def advance(X0, A_in, *args):
    """The compiled step (one call for all rows; the arguments of :data:`advance_serial`):
    batches of ``kernel.PARALLEL_MIN_ROWS`` rows or more run on all threads, as
    :func:`kernel.rk4_batch` does."""
    if X0.shape[0] < kernel.PARALLEL_MIN_ROWS or numba.config.NUMBA_NUM_THREADS < 2:
        return advance_serial(X0, A_in, *args)
    with kernel.PARALLEL_LOCK:
        return advance_parallel(X0, A_in, *args)


# --- the realistic step's compiled pieces (formation_env.realism) --------------------------------
# The default step (advance) is not touched: these run only when a navigation, actuator or
# dispersion option is on.
@njit(cache=True)
def advance_given_input(X0, U, phys, ep, c, out):
    """RK4 and evaluation of every row (on the calling thread) under a given input U (n, 6)
    [N, N m] instead of the action map of the command: the delivered force and torque of an
    imperfect actuator. ``out.A`` (n, 6) holds the applied command in units of the limits
    (what the reward's effort term and the delta-v count)."""
    phys, ep, out = Physics(*phys), Episode(*ep), Outputs(*out)
    n = X0.shape[0]
    P, X, substeps = phys.P, out.X, phys.substeps
    h = phys.dt / substeps
    for ch in range((n + _CHUNK - 1) // _CHUNK):
        lo, hi = ch * _CHUNK, min(n, (ch + 1) * _CHUNK)
        _rk4_rows(X0, U, P, h, substeps, X, lo, hi)
        _finish_chunk(X0, ep, c, False, out, lo, hi)


@njit(cache=True)
def observe_rows(X, T, steps, c, obs):
    """The observation rows obs (n, obs_dim) of the states X (n, 26) with targets T (n, 7) at
    ``steps`` (n,) steps since the reset (:func:`formation_env.task.formation.observe_one`)."""
    for i in range(X.shape[0]):
        observe_one(X[i], T, i, steps[i], c, obs[i])
