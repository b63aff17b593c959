"""Config loading: the zoo schema, overrides, validation with clear errors."""

from __future__ import annotations

import pytest
import torch

from agents import ALGOS
from agents.hyperparams import (
    build_policy_kwargs,
    load_hyperparams,
    merge_env_kwargs,
    parse_key_values,
    split,
    validate,
)

from .conftest import ENV


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_shipped_configs_are_valid(algo):
    hp = load_hyperparams(algo, ENV)
    validate(hp, algo, ALGOS[algo], f"configs/{algo}.yml")
    settings, kwargs = split(hp, n_actions=6)
    assert settings["n_timesteps"] > 0 and settings["n_envs"] >= 1
    assert isinstance(kwargs.get("policy_kwargs", {}), dict)


def test_default_block_applies_to_other_env_ids(tmp_path):
    path = tmp_path / "sac.yml"
    path.write_text("default:\n  n_timesteps: 7\n  gamma: 0.9\nMy-v0:\n  gamma: 0.5\n")
    assert load_hyperparams("sac", "Other-v0", path=path) == {"n_timesteps": 7, "gamma": 0.9}
    assert load_hyperparams("sac", "My-v0", path=path) == {"n_timesteps": 7, "gamma": 0.5}


def test_parse_key_values_is_yaml_not_eval():
    out = parse_key_values(["gamma:0.9", "policy_kwargs:{net_arch: [32, 32]}", "name:abc",
                            "train_freq:[1, episode]"])
    assert out == {"gamma": 0.9, "policy_kwargs": {"net_arch": [32, 32]}, "name": "abc",
                   "train_freq": [1, "episode"]}
    assert parse_key_values(["x:__import__('os')"])["x"] == "__import__('os')"
    with pytest.raises(ValueError, match="key:value"):
        parse_key_values(["novalue"])


def test_unknown_key_is_named():
    with pytest.raises(ValueError, match="'learnig_rate'"):
        validate({"learnig_rate": 1e-3}, "sac", ALGOS["sac"])
    with pytest.raises(ValueError, match="'n_epochs'"):
        validate({"n_epochs": 8}, "sac", ALGOS["sac"])  # a PPO key
    with pytest.raises(ValueError, match="frame_stack"):
        validate({"frame_stack": 4}, "ppo", ALGOS["ppo"])


def test_policy_kwargs_must_be_a_mapping():
    with pytest.raises(ValueError, match="policy_kwargs must be a YAML mapping"):
        validate({"policy_kwargs": "dict(net_arch=[64])"}, "sac", ALGOS["sac"])
    with pytest.raises(ValueError, match="env_kwargs must be a YAML mapping"):
        validate({"env_kwargs": "actuators"}, "sac", ALGOS["sac"])


def test_env_kwargs_merge_section_by_section():
    base = {"actuators": {"action_exponent": 3.0}, "scenario": "default"}
    over = {"actuators": {"max_torque": 2e-5}, "scenario": "hard", "task": {"max_rate": 0.5}}
    assert merge_env_kwargs(base, over) == {
        "actuators": {"action_exponent": 3.0, "max_torque": 2e-5}, "scenario": "hard",
        "task": {"max_rate": 0.5}}
    assert base == {"actuators": {"action_exponent": 3.0}, "scenario": "default"}  # unchanged
    assert merge_env_kwargs(None, None) == {}


def test_policy_kwargs_classes_by_name():
    out = build_policy_kwargs({"activation_fn": "tanh", "optimizer_class": "AdamW",
                               "net_arch": {"pi": [8], "qf": [8]}})
    assert out["activation_fn"] is torch.nn.Tanh
    assert out["optimizer_class"] is torch.optim.AdamW
    assert build_policy_kwargs({"activation_fn": "nn.ReLU"})["activation_fn"] is torch.nn.ReLU
    with pytest.raises(ValueError, match="activation_fn"):
        build_policy_kwargs({"activation_fn": "os.system"})


def test_schedules_and_noise():
    _, kw = split({"learning_rate": "lin_1e-3", "noise_type": "normal", "noise_std": 0.2,
                   "n_envs": 4, "train_freq": [1, "episode"]}, n_actions=6)
    assert kw["learning_rate"](1.0) == pytest.approx(1e-3)
    assert kw["learning_rate"](0.5) == pytest.approx(5e-4)
    assert kw["action_noise"]().shape == (4, 6)
    assert kw["train_freq"] == (1, "episode")
    with pytest.raises(ValueError, match="learning_rate"):
        split({"learning_rate": "fast"})


def test_a_scenario_block_replaces_the_env_block(tmp_path):
    path = tmp_path / "ppo.yml"
    path.write_text("default:\n  n_timesteps: 7\nMy-v0:\n  gamma: 0.5\n  env_kwargs: {a: 1}\n"
                    "My-v0@slow:\n  gamma: 0.9\n")
    assert load_hyperparams("ppo", "My-v0", path=path, scenario="slow") == {"n_timesteps": 7,
                                                                         "gamma": 0.9}
    # a scenario without a block of its own takes the env id's
    assert load_hyperparams("ppo", "My-v0", path=path, scenario="fast") == load_hyperparams(
        "ppo", "My-v0", path=path)


def test_train_takes_the_fuel_recipe_for_the_fuel_scenario():
    from agents.train import build_parser, prepare

    plan = prepare(build_parser().parse_args(["--algo", "ppo", "--seed", "0",
                                              "--env-kwargs", "scenario:fuel"]))
    shipped = load_hyperparams("ppo", ENV, scenario="fuel")
    assert plan["args"].env_kwargs == {"scenario": "fuel"}  # not the default task's overrides
    assert plan["hp"]["gamma"] == shipped["gamma"] != load_hyperparams("ppo", ENV)["gamma"]
    validate(shipped, "ppo", ALGOS["ppo"], "configs/ppo.yml")


@pytest.mark.parametrize(("flags", "want"), [([], 50), (["--eval-episodes", "7"], 7),
                                             (["-params", "eval_episodes:9"], 9)])
def test_the_recipes_eval_episodes_unless_the_command_line_says(flags, want):
    """The goal env's recipe evaluates 50 episodes (random targets), the default one 20 (no
    eval_episodes); --eval-episodes and -params override."""
    from agents.train import DEFAULT_EVAL_EPISODES, build_parser, prepare

    argv = ["--algo", "sac", "--seed", "0", "-f", "/nonexistent-not-written"]
    plan = prepare(build_parser().parse_args([*argv, "--env", "FormationGoal6DOF-v0", *flags]))
    assert plan["args"].eval_episodes == want
    assert load_hyperparams("sac", "FormationGoal6DOF-v0")["eval_episodes"] == 50
    assert prepare(build_parser().parse_args(argv)).get("args").eval_episodes == \
        DEFAULT_EVAL_EPISODES == 20
