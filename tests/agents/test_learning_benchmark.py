"""benchmarks/learning.py's --scenario: the controllers and the training runs fly it."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from .conftest import ROOT


@pytest.fixture(scope="module")
def learning():
    sys.path.insert(0, str(ROOT / "benchmarks"))  # the script imports machine.py beside it
    try:
        spec = importlib.util.spec_from_file_location("learning", ROOT / "benchmarks" /
                                                      "learning.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    return module


def test_with_scenario_joins_the_env_kwargs(learning):
    assert learning.with_scenario([], "realistic") == ["--env-kwargs", "scenario:realistic"]
    assert learning.with_scenario(["-n", "100", "--env-kwargs", "task:{a: 1}"], "hard") == [
        "-n", "100", "--env-kwargs", "scenario:hard", "task:{a: 1}"]


def test_controllers_fly_the_scenario(learning, monkeypatch, tmp_path):
    seen = []

    class Stop(Exception):
        pass

    def fake_make_venv(env_id, n, kind, seed, env_kwargs, **kw):
        seen.append(env_kwargs)
        raise Stop

    monkeypatch.setattr(learning, "make_venv", fake_make_venv)
    with pytest.raises(Stop):
        learning.main(["--scenario", "realistic", "--algos", "ppo", "--seeds", "0",
                       "--episodes", "1", "-f", str(tmp_path)])
    assert seen == [{"scenario": "realistic"}]
