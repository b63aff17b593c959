"""Configuration: defaults, YAML scenarios, overrides and validation errors."""

import dataclasses
import warnings

import gymnasium as gym
import pytest

from formation_env.config import (
    EnvConfig,
    ScenarioConfig,
    TaskConfig,
    available_scenarios,
    load_config,
    make_config,
)
from formation_env.dynamics.params import Spacecraft
from formation_env.envs import Formation6DOFEnv


def test_default_yaml_equals_dataclass_defaults():
    cfg = load_config("default")
    ref = EnvConfig()
    for f in dataclasses.fields(EnvConfig):
        if f.name != "description":
            assert getattr(cfg, f.name) == getattr(ref, f.name), f.name


def test_scenarios_exist_and_load():
    assert {"default", "seed", "hard"} <= set(available_scenarios())
    seed = load_config("seed")
    assert seed.scenario.leader_mode == "controlled"
    assert seed.scenario.actuators.max_force >= 1.4  # holds against the follower's full J2
    assert seed.scenario.orbit.true_anomaly_deg == (0.0, 0.0)
    assert load_config("hard").scenario.actuators.max_force == 0.1
    assert seed.name == "seed"


def test_round_trip():
    cfg = make_config("seed", task={"randomize_target": True})
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def test_overrides_merge_key_by_key():
    cfg = make_config("default", orbit={"eccentricity": 0.1}, actuators={"max_force": 1.0},
                      leader_mode="controlled", task={"keep_out_radius": 3.0}, dt=0.5)
    assert cfg.scenario.orbit.eccentricity == 0.1
    assert cfg.scenario.orbit.inclination_deg == 10.0
    assert cfg.scenario.actuators.max_force == 1.0
    assert cfg.scenario.actuators.max_torque == 1e-4
    assert cfg.scenario.leader_mode == "controlled"
    assert cfg.scenario.dt == 0.5
    assert cfg.task.keep_out_radius == 3.0


def test_gym_make_kwargs_reach_the_env():
    env = gym.make("Formation6DOF-v0", scenario="hard", actuators={"force_frame": "body"})
    u = env.unwrapped
    assert u.config.scenario.actuators.max_force == 0.1
    assert u.model_params.force_frame == "body"
    assert list(u.action_scale) == [0.1, 0.1, 0.1, 1e-4, 1e-4, 1e-4]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"actuators": {"max_force": -1.0}}, "scenario.actuators.max_force"),
        ({"actuators": {"max_force": float("nan")}}, "scenario.actuators.max_force"),
        ({"actuators": {"action_exponent": 0.5}}, "scenario.actuators.action_exponent"),
        ({"orbit": {"eccentricity": 1.2}}, "scenario.orbit.eccentricity"),
        ({"orbit": {"perigee_radius": 6000e3}}, "scenario.orbit.perigee_radius"),
        ({"orbit": {"true_anomaly_deg": [10.0, 0.0]}}, "scenario.orbit.true_anomaly_deg"),
        ({"follower": {"mass": 0.0}}, "scenario.follower.mass"),
        ({"leader": {"inertia": [1.0, -1.0, 1.0]}}, "scenario.leader.inertia[1]"),
        ({"leader_mode": "perfect"}, "scenario.leader_mode"),
        ({"substeps": 0}, "scenario.substeps"),
        ({"substeps": 1.5}, "scenario.substeps"),
        ({"dt": 0.0}, "scenario.dt"),
        ({"task": {"keep_out_radius": 0.0}}, "task.keep_out_radius"),
        ({"task": {"keep_out_radius": 20.0}}, "task.start_position"),
        ({"task": {"escape_radius": 100.0}}, "task.escape_radius"),
        ({"task": {"target_quaternion": [1.0, 1.0, 0.0, 0.0]}}, "task.target_quaternion"),
        ({"task": {"max_rate": "fast"}}, "task.max_rate"),
        ({"task": {"randomize_target": 1}}, "task.randomize_target"),
        ({"reward": {"terminal_gamma": 1.0}}, "reward.terminal_gamma"),
        ({"reward": {"position_kernel_scales": [1.0, 0.0]}}, "reward.position_kernel_scales[1]"),
        ({"observation": {"clip": 0.5}}, "observation.clip"),
    ],
)
def test_bad_values_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        gym.make("Formation6DOF-v0", **kwargs)


@pytest.mark.parametrize("inertia", [[1.0, 1.0, 5.0], [[1, 0, 0], [0, 1, 0], [0, 0, 2.01]]])
def test_an_inertia_no_rigid_body_has_warns(inertia):
    with pytest.warns(UserWarning, match=r"scenario\.follower\.inertia is not a rigid body's"):
        make_config(follower={"inertia": inertia})


def test_a_flat_plate_inertia_is_accepted_and_the_core_takes_any_spd_inertia():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cfg = make_config(follower={"inertia": [1.0, 1.0, 2.0]})
    assert cfg.scenario.follower.inertia[2] == 2.0
    # the physics core integrates any symmetric positive-definite inertia (the env refuses it)
    assert Spacecraft(inertia=(1.0, 1.0, 5.0)).inertia == (1.0, 1.0, 5.0)


def test_errors_state_the_allowed_range():
    with pytest.raises(ValueError, match=r"scenario.orbit.eccentricity must be in \[0, 0.9\]"):
        make_config(orbit={"eccentricity": 0.95})
    with pytest.raises(ValueError, match=r"one of \('free', 'controlled'\)"):
        make_config(leader_mode="x")


def test_unknown_keys_and_names():
    with pytest.raises(ValueError, match=r"unknown scenario 'nope'.*available"):
        gym.make("Formation6DOF-v0", scenario="nope")
    with pytest.raises(ValueError, match="does not exist"):
        gym.make("Formation6DOF-v0", scenario="/no/such/file.yml")
    with pytest.raises(ValueError, match="unknown argument 'thrust'"):
        gym.make("Formation6DOF-v0", thrust=1.0)
    with pytest.raises(ValueError, match=r"task.keepout"):
        make_config(task={"keepout": 1.0})
    with pytest.raises(ValueError, match=r"scenario.actuators.max_thrust"):
        EnvConfig.from_dict({"scenario": {"actuators": {"max_thrust": 1.0}}})
    with pytest.raises(ValueError, match="render_mode"):
        Formation6DOFEnv(render_mode="ascii")


def test_yaml_file_errors_name_the_file(tmp_path):
    path = tmp_path / "bad.yml"
    path.write_text("task:\n  escape_radius: -5.0\n")
    with pytest.raises(ValueError, match=r"bad.yml: task.escape_radius"):
        load_config(str(path))
    path.write_text("scenario:\n  actuators:\n    max_force: 1.0\n")
    assert load_config(str(path)).scenario.actuators.max_force == 1.0


def test_scenario_files_are_parsed_once_and_reread_when_edited(tmp_path):
    """gym.make reuses the parsed file (a frozen EnvConfig); an edit, even of the same size
    within the same clock tick, is seen at the next load."""
    path = tmp_path / "s.yml"
    path.write_text("scenario:\n  actuators:\n    max_force: 1.0\n")
    first = load_config(str(path))
    assert load_config(str(path)) is first
    path.write_text("scenario:\n  actuators:\n    max_force: 2.0\n")
    assert load_config(str(path)).scenario.actuators.max_force == 2.0
    assert load_config("default") is load_config("default")


def test_dataclasses_are_frozen_and_typed():
    cfg = ScenarioConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.dt = 2.0
    assert TaskConfig(target_position=[1e2, 70, 50]).target_position == (100.0, 70.0, 50.0)
