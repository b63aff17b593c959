"""The functions of :mod:`agents.envs` and :mod:`agents.residual` that the training modules
call, imported on their first call: torch, SB3 and the env modules are imported after the
command line is parsed, so that ``--help`` and a refused flag answer at once instead of after
seconds of imports."""

from __future__ import annotations


# torch, SB3 and the env modules are imported on first use, after the command line is parsed:
# ``--help`` and a refused flag answer at once instead of after seconds of imports.
def _lazy(module: str, name: str):
    def call(*args, **kwargs):
        import importlib

        return getattr(importlib.import_module(module), name)(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    call.__doc__ = f"``{module}.{name}`` (imported on the first call)."
    return call


find_vecnormalize = _lazy("agents.envs", "find_vecnormalize")
is_goal = _lazy("agents.envs", "is_goal")
is_multi = _lazy("agents.envs", "is_multi")
make_raw_venv = _lazy("agents.envs", "make_raw_venv")
make_venv = _lazy("agents.envs", "make_venv")
quiet_load = _lazy("agents.envs", "quiet_load")
resolve_vec_env = _lazy("agents.envs", "resolve_vec_env")
check_residual = _lazy("agents.residual", "check_residual")
