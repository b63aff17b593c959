"""The task layer: a task is a module here. :mod:`.formation` is the default task (reward terms,
observation and record layouts, coefficients, the compiled per-env evaluation), built from the
features any task reuses (:mod:`.features`) and the formulas each defined once: the guidance
law (:mod:`.guidance`), the step counts of the success hold and the arrival time (:mod:`.hold`)
and the termination reward (:mod:`.terminal`).

Each formula is a numba ``@njit(cache=True, inline="always")`` function of scalars (or tuples)
that the compiled step (:mod:`formation_env.stepping`) inlines and that Python calls as it is (a
numba dispatcher); where array code needs it elementwise, a numba ufunc built on the same scalar
function stands beside it in the same module (never a second copy of the formula).

Callers: :mod:`.formation` and :mod:`formation_env.stepping` (the compiled step and observation),
:mod:`formation_env.multi.formation` (the multi env's guidance error and termination penalty),
:mod:`agents.controllers` (the PD+ controller's velocity and rate commands),
:mod:`agents.optimal` (the hold window). :mod:`agents.goal`'s torch feature extractor keeps a
torch copy of the guidance law, held equal to :func:`.guidance.guidance_error` by
``tests/task``; the guidance defaults are ``reward.guidance_*`` of :mod:`formation_env.config`.
"""

from formation_env.dynamics import compile_cache
from formation_env.task.guidance import (
    guidance_command,
    guidance_error,
    guidance_gain,
    guidance_gains,
)
from formation_env.task.hold import arrival_steps, hold_steps, step_count
from formation_env.task.terminal import terminal_penalties, terminal_penalty

# the task's compiled functions are cached like the kernels (keyed on the package's numba
# sources), also where no kernel is imported
compile_cache.install()

__all__ = [
    "arrival_steps",
    "guidance_command",
    "guidance_error",
    "guidance_gain",
    "guidance_gains",
    "hold_steps",
    "step_count",
    "terminal_penalties",
    "terminal_penalty",
]
