"""The uncoordinated PD+ baseline (agents.multi_baselines, run by benchmarks/multi_pd.py): it
collides on the crossing reconfiguration and not on the triangle."""

import pytest

pytest.importorskip("pettingzoo")

from agents.multi_baselines import PDPolicy, plot, run_episode
from formation_env.multi import parallel_env


def test_pd_collides_on_the_crossing(tmp_path):
    env = parallel_env(formation="crossing")
    outcome, path = run_episode(env, PDPolicy(env), 0)
    assert outcome["collision"] and not outcome["success"]
    assert outcome["min_separation"] <= env.collision_radius
    assert path.shape == (outcome["steps"] + 1, 3, 3)
    plot(path, env.geometry, outcome, tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 0


def test_pd_keeps_apart_on_the_triangle():
    env = parallel_env(formation="triangle", task={"max_episode_steps": 400})
    outcome, _ = run_episode(env, PDPolicy(env), 0)
    assert not outcome["collision"] and outcome["causes"] == []
    # no near miss either: twice the collision radius (measured 14.0 m)
    assert outcome["steps"] == 400 and outcome["min_separation"] > 2 * env.collision_radius
