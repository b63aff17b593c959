"""The termination reward: a terminated episode receives ``(min(r, 0) - r_max) / (1 - gamma)``
on its last step, r that step's dense reward, r_max ``reward.max_reward`` and gamma
``reward.terminal_gamma``: worse than receiving min(r, 0) forever, by the largest reward
forever, so ending never pays.

* :func:`terminal_penalty` -- of scalars (compiled code inlines it);
* :func:`terminal_penalties` -- its numba ufunc for arrays.

Callers: :mod:`formation_env.task.formation` (``evaluate_one``),
:mod:`formation_env.multi.formation`
(``terminal_penalty``).
"""

from __future__ import annotations

from numba import njit, vectorize


@njit(cache=True, inline="always")
def terminal_penalty(r, r_max, gamma):
    """``(min(r, 0) - r_max) / (1 - gamma)``."""
    return (min(r, 0.0) - r_max) / (1.0 - gamma)


@vectorize(cache=True)
def terminal_penalties(r, r_max, gamma):
    """:func:`terminal_penalty` elementwise (a numpy ufunc: broadcasts its arguments)."""
    return terminal_penalty(r, r_max, gamma)
