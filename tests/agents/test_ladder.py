"""benchmarks/ladder.py: the rungs are one step each, a policy keeps its interface on every rung."""

from __future__ import annotations

import itertools

import gymnasium as gym
import numpy as np
import pytest

from agents.hyperparams import parse_key_values
from formation_env.config import make_config

from .conftest import load_benchmark


@pytest.fixture(scope="module")
def ladder():
    return load_benchmark("ladder")


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _config(kwargs):
    kwargs = dict(kwargs)
    return make_config(kwargs.pop("scenario"), **kwargs)


def _differences(a, b):
    fa, fb = _flat(a.to_dict()), _flat(b.to_dict())
    return {k for k in fa if fa[k] != fb[k] and k not in ("name", "description")}


def test_each_rung_is_one_step_up(ladder):
    configs = [_config(kwargs) for _, _, kwargs in ladder.RUNGS]
    names = ladder.RUNG_NAMES
    assert names == ("cw", "elliptic", "j2", "drag", "free_leader", "realistic")
    cw = configs[0].scenario
    assert cw.orbit.eccentricity == 0.0
    assert not (cw.perturbations.j2 or cw.perturbations.drag or cw.perturbations.gravity_gradient)
    assert not configs[0].scenario.realistic
    steps = [_differences(a, b) for a, b in itertools.pairwise(configs)]
    assert steps[0] == {"scenario.orbit.eccentricity"}
    assert steps[1] == {"scenario.perturbations.j2", "scenario.perturbations.gravity_gradient"}
    assert steps[2] == {"scenario.perturbations.drag"}
    assert steps[3] == {"scenario.leader_attitude"}
    assert {k.split(".")[1] for k in steps[4]} >= {"navigation", "actuators", "dispersion"}
    assert configs[4].scenario.leader_attitude == "rigid"
    assert configs[5].scenario.realistic and configs[5].scenario.leader_attitude == "rigid"
    # the drag rung is the default task; both spacecraft are perturbed on every rung
    assert not _differences(configs[3], make_config("default"))
    assert all(c.scenario.leader_mode == "free" for c in configs)


def test_the_bottom_and_top_rungs_make_the_same_spaces(ladder):
    spaces = set()
    for rung in ("cw", "realistic"):
        env = gym.make("Formation6DOF-v0", **ladder.rung_kwargs(rung))
        obs, _ = env.reset(seed=0)
        assert np.all(np.isfinite(obs))
        spaces.add((env.observation_space.shape, env.action_space.shape))
        env.close()
    assert len(spaces) == 1


def test_a_policy_keeps_its_interface_and_flies_the_rung_s_physics(ladder):
    trained = {"actuators": {"action_exponent": 3.0}, "observation": {"guidance_features": True},
               "reward": {"guidance_max_speed": 0.2}, "scenario": "realistic",
               "leader_attitude": "rigid"}
    flown = ladder.flown_kwargs(trained, "cw")
    assert flown == {"actuators": {"action_exponent": 3.0},
                     "observation": {"guidance_features": True},
                     "reward": {"guidance_max_speed": 0.2}, **ladder.rung_kwargs("cw")}
    config = _config(flown)
    assert config.scenario.actuators.action_exponent == 3.0
    assert not config.scenario.realistic and config.scenario.leader_attitude == "lvlh"
    up = _config(ladder.flown_kwargs({"observation": {"guidance_features": True},
                                      **ladder.rung_kwargs("cw")}, "realistic"))
    assert up.scenario.realistic and up.scenario.orbit.eccentricity == 0.2
    assert up.observation.guidance_features
    assert ladder.flown_kwargs(None, "j2") == ladder.rung_kwargs("j2")
    with pytest.raises(ValueError, match="rung must be one of"):
        ladder.rung_kwargs("moon")


@pytest.mark.parametrize("rung", ["cw", "j2", "realistic"])
def test_the_training_command_parses_back_to_the_rung(ladder, rung):
    assert parse_key_values(ladder.cli_kwargs(ladder.rung_kwargs(rung))) == \
        ladder.rung_kwargs(rung)


def test_the_table_gives_the_iqm_over_seeds_and_each_seed(ladder):
    def cell(policy, trained, seed, success, dv):
        return {"rung": "cw", "policy": policy, "trained_on": trained, "seed": seed,
                "success_rate": success, "success_rate_low": success - 0.05,
                "success_rate_high": min(1.0, success + 0.05), "delta_v": dv,
                "delta_v_low": dv - 0.1, "delta_v_high": dv + 0.1, "dv_ratio_pd": dv / 1.6}

    cells = [cell("pd", "-", "-", 1.0, 1.6)] + [
        cell("ppo", "cw", s, v, 1.0 + s / 10) for s, v in enumerate([1.0, 0.5, 0.9])]
    rows = ladder.aggregate(cells)
    assert [r["kind"] for r in rows] == ["controller", "learned"]
    learned = rows[1]
    assert learned["success_by_seed"] == [1.0, 0.5, 0.9]
    value, low, high = learned["success_iqm"]
    assert low <= value <= high and 0.5 <= value <= 1.0
    md = ladder.markdown(rows, ["header"])
    assert "| cw | ppo | cw |" in md and "100% / 50% / 90%" in md
