"""The uncoordinated PD+ baseline (benchmarks/multi_pd.py): it collides on the crossing
reconfiguration and not on the triangle."""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("pettingzoo")

from formation_env.multi import parallel_env

_SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "multi_pd.py"
_spec = importlib.util.spec_from_file_location("multi_pd", _SCRIPT)
multi_pd = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(multi_pd)
plot, run_episode = multi_pd.plot, multi_pd.run_episode


def test_pd_collides_on_the_crossing(tmp_path):
    env = parallel_env(formation="crossing")
    outcome, path = run_episode(env, multi_pd.PDPolicy(env), 0)
    assert outcome["collision"] and not outcome["success"]
    assert outcome["min_separation"] <= env.collision_radius
    assert path.shape == (outcome["steps"] + 1, 3, 3)
    plot(path, env.geometry, outcome, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 0


def test_pd_keeps_apart_on_the_triangle():
    env = parallel_env(formation="triangle", task={"max_episode_steps": 400})
    outcome, _ = run_episode(env, multi_pd.PDPolicy(env), 0)
    assert not outcome["collision"] and outcome["causes"] == []
    assert outcome["steps"] == 400 and outcome["min_separation"] > 10.0
