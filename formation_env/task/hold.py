"""Step counts of the task's durations: the success hold and the arrival time.

* :func:`step_count` -- ``ceil(duration / dt - 1e-9)``: the first step count k with
  ``k dt >= duration`` (the 1e-9 absorbs the rounding of a duration that is a whole number of
  steps);
* :func:`hold_steps` -- the consecutive steps the success tolerances must hold:
  ``max(1, step_count(task.success_hold_time, dt))``;
* :func:`arrival_steps` -- the steps before the position terms count:
  ``max(0, step_count(task.arrival_time, dt))``.

Plain numba functions of scalars (called from Python as they are; they return ints).

Callers: :mod:`formation_env.core` (the packed coefficients ``HOLD_STEPS`` and ``ARRIVAL``),
:mod:`agents.optimal` (``Transfer.from_config``, ``floor_of_seed``, ``replay``).
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def step_count(duration, dt):
    """The first step count k with ``k dt >= duration`` (may be <= 0)."""
    return math.ceil(duration / dt - 1e-9)


@njit(cache=True)
def hold_steps(hold_time, dt):
    """Consecutive steps inside the success tolerances for a success: at least 1."""
    return max(1, step_count(hold_time, dt))


@njit(cache=True)
def arrival_steps(arrival_time, dt):
    """Steps since the reset before the arrival time has come: at least 0."""
    return max(0, step_count(arrival_time, dt))
