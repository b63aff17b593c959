"""One schema: the generated reference page, the env docstring's tables and the seed's helper
agree with the declarations."""

import re
from pathlib import Path

import numpy as np

from formation_env import core
from formation_env.config import ActuatorConfig, ObservationConfig, config_tables, load_config
from formation_env.envs.formation import Formation6DOFEnv
from formation_env.simulation import seed_scenario

DOCS = Path(__file__).resolve().parents[2] / "docs" / "config.md"


def test_docs_config_md_is_generated_from_the_schema():
    assert DOCS.read_text() == config_tables(), (
        "docs/config.md is stale: python -m formation_env.config > docs/config.md")


def _section(doc, title):
    return doc.split(f"## {title}")[1].split("\n    ## ")[0]


def test_env_docstring_observation_table_matches_the_layout():
    rows = re.findall(r"^\s*\|\s*(\d+)(?:-(\d+))?\s*\|", _section(Formation6DOFEnv.__doc__,
                                                                  "Observation Space"), re.M)
    spans = [(int(a), int(b or a)) for a, b in rows]
    blocks = [(b.start, b.start + b.size - 1) for b in core.OBSERVATION.blocks]
    assert spans == blocks
    high = core.observation_bounds(core.make_params(load_config().replace(
        task={"randomize_target": True},
        observation={"guidance_features": True, "time_to_go": True})))[1]
    bounds = re.findall(r"\|\s*(\d+)\s*\|\s*$", _section(Formation6DOFEnv.__doc__,
                                                         "Observation Space"), re.M)
    assert [float(b) for b in bounds] == [float(high[s]) for s, _ in blocks]


def _number_after(doc, pattern):
    found = re.findall(pattern + r"\s*([-+0-9.e]+)", doc)
    assert found, pattern
    return [float(v) for v in found]


def test_env_docstring_defaults_match_the_schema():
    doc = Formation6DOFEnv.__doc__
    act, obs = ActuatorConfig(), ObservationConfig()
    assert _number_after(doc, r"``max_force`` =") == [act.max_force]
    assert _number_after(doc, r"``max_torque`` =") == [act.max_torque]
    assert _number_after(doc, r"\| e_p /") == [obs.position_scale]
    assert _number_after(doc, r"\| v /") == [obs.velocity_scale]
    assert _number_after(doc, r"\| w_r /") == [obs.rate_scale]
    assert _number_after(doc, r"tanh\(e_p /") == [obs.fine_position]
    assert _number_after(doc, r"tanh\(v /") == [obs.fine_velocity]
    assert _number_after(doc, r"tanh\(phi /") == [obs.fine_angle]
    assert _number_after(doc, r"tanh\(w_r /") == [obs.fine_rate]
    assert _number_after(doc, r"clipped to \+-``observation.clip`` \(") == [obs.clip]


def test_seed_scenario_is_the_seed_config():
    _, x0 = seed_scenario()
    cfg = load_config("seed")
    x = core.initial(np.random.default_rng(0), cfg, 1).x[0]
    np.testing.assert_allclose(x, x0, rtol=1e-12, atol=1e-9)
