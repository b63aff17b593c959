"""Suite-wide guards.

rl-baselines3-zoo patches Gymnasium when it is imported (``rl_zoo3.gym_patches`` replaces
``TimeLimit`` with one that adds ``info["TimeLimit.truncated"]``). A test that imports the zoo
in this process would change what ``gym.make(..., max_episode_steps=N)`` returns for every test
after it (seen: the vector-env-equals-single-envs tests failed only in the full suite). The
fixture below puts Gymnasium's own classes back after each test module.
"""

import importlib

import pytest

_PATCHED = ("gymnasium.wrappers", "gymnasium.wrappers.common", "gymnasium.envs.registration")


@pytest.fixture(autouse=True, scope="module")
def _restore_gymnasium_time_limit():
    modules = [importlib.import_module(m) for m in _PATCHED]
    saved = [m.__dict__.get("TimeLimit") for m in modules]
    yield
    for module, cls in zip(modules, saved):
        if cls is not None:
            module.TimeLimit = cls
