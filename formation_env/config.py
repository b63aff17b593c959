"""Typed, validated configuration of the Formation6DOF environment, and YAML scenario loading.

An :class:`EnvConfig` has four sections:

* :class:`ScenarioConfig` -- the physics: orbit (:class:`OrbitConfig`), the two spacecraft and
  the perturbation switches (the physics core's own
  :class:`~formation_env.dynamics.params.Spacecraft` and
  :class:`~formation_env.dynamics.params.Perturbations`), actuators (:class:`ActuatorConfig`),
  relative navigation (:class:`NavigationConfig`), per-episode dispersion of the follower's
  parameters (:class:`DispersionConfig`), leader mode and attitude, control step and RK4
  substeps;
* :class:`TaskConfig` -- start distribution, target, episode-ending limits, success tolerances;
* :class:`RewardConfig` -- the guidance field and the reward weights;
* :class:`ObservationConfig` -- the observation's scales.

Every field is declared once (default, allowed range, unit, meaning) with
:mod:`formation_env.schema`, the sections in :mod:`formation_env.config_sections` (re-exported
here), :class:`EnvConfig` here: a bad value raises ``ValueError`` naming the field by its full
path (``task.keep_out_radius``), the value and the allowed range; each class docstring ends with
its table, and docs/config.md holds them all (a test keeps it current, another holds
``configs/envs/default.yml`` equal to the defaults).

Scenario files live in ``configs/envs/<name>.yml`` at the repository root; a wheel carries the
same files as package data in ``formation_env/scenarios/`` (see :data:`SCENARIO_DIR`). A file
holds any subset of the sections; what it leaves out keeps the default, an unknown key is an
error. ``load_config("seed")`` loads a named scenario, ``load_config("path/to/file.yml")`` a
file; :meth:`EnvConfig.replace` applies keyword overrides the way ``gym.make`` does.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from formation_env import schema
from formation_env.config_sections import (
    FORCE_FRAMES,
    LEADER_ATTITUDES,
    LEADER_MODES,
    ActuatorConfig,
    DispersionConfig,
    NavigationConfig,
    ObservationConfig,
    OrbitConfig,
    RewardConfig,
    ScenarioConfig,
    TaskConfig,
)
from formation_env.dynamics.params import Perturbations, Spacecraft
from formation_env.schema import FieldError, Section

__all__ = [
    "FORCE_FRAMES",
    "LEADER_ATTITUDES",
    "LEADER_MODES",
    "SCENARIO_DIR",
    "ActuatorConfig",
    "DispersionConfig",
    "EnvConfig",
    "NavigationConfig",
    "ObservationConfig",
    "OrbitConfig",
    "Perturbations",
    "RewardConfig",
    "ScenarioConfig",
    "Spacecraft",
    "TaskConfig",
    "available_scenarios",
    "load_config",
    "make_config",
]


def _scenario_dir() -> Path:
    """The packaged ``formation_env/scenarios`` (a wheel install) if present, else the
    repository's ``configs/envs`` (a source tree or an editable install)."""
    here = Path(__file__).resolve().parent
    packaged = here / "scenarios"
    return packaged if packaged.is_dir() else here.parent / "configs" / "envs"


#: Folder of the named scenarios: ``configs/envs`` at the repository root, the one copy that is
#: edited; a wheel carries it as ``formation_env/scenarios`` (pyproject.toml's package-dir).
SCENARIO_DIR = _scenario_dir()


@schema.section
class EnvConfig(Section):
    """The whole environment configuration."""

    scenario: ScenarioConfig = schema.subsection(ScenarioConfig, doc="the physics")
    task: TaskConfig = schema.subsection(TaskConfig, doc="start, target, end, success")
    reward: RewardConfig = schema.subsection(RewardConfig, doc="guidance and weights")
    observation: ObservationConfig = schema.subsection(ObservationConfig, doc="scales")
    name: str = schema.text("default", doc="a label (the scenario file's name)")
    description: str = schema.text("", doc="free text")

    def _check(self):
        """A fixed arrival must leave the success hold time before the time limit."""
        task = self.task
        limit = task.max_episode_steps * self.scenario.dt
        if task.arrival_time > 0.0 and task.arrival_time + task.success_hold_time > limit:
            raise FieldError(
                "task.arrival_time",
                f"+ task.success_hold_time = {task.arrival_time:g} + "
                f"{task.success_hold_time:g} s must not exceed the time limit "
                f"task.max_episode_steps * scenario.dt = {limit:g} s "
                f"(in [0, {max(limit - task.success_hold_time, 0.0):g}] s), got "
                f"{task.arrival_time!r}")

    def replace(self, **overrides):
        """A copy with overrides merged in, the way ``gym.make`` keyword arguments are.

        Keys are :class:`ScenarioConfig` fields (``orbit``, ``leader``, ``follower``,
        ``perturbations``, ``actuators``, ``leader_mode``, ``leader_attitude``, ``dt``,
        ``substeps``) and the sections ``task``, ``reward``, ``observation``. Section values are
        mappings merged key by key into the current values (or dataclass instances that replace
        them).
        """
        if not overrides:
            return self
        data = self.to_dict()
        scenario_keys = {f.name for f in ScenarioConfig.schema_fields()}
        top_keys = {"task", "reward", "observation", "name", "description"}
        for key, value in overrides.items():
            if isinstance(value, Section):
                value = value.to_dict()
            if key in scenario_keys:
                data["scenario"][key] = merge_overrides(data["scenario"][key], value)
            elif key in top_keys:
                data[key] = merge_overrides(data[key], value)
            else:
                raise ValueError(
                    f"unknown argument {key!r} for Formation6DOF-v0; allowed: "
                    f"{sorted(scenario_keys | top_keys | {'scenario', 'render_mode'})}"
                )
        return EnvConfig.from_dict(data)


def merge_overrides(base, new):
    """``new`` merged into ``base`` key by key where both are mappings (nested), else ``new``:
    how ``gym.make`` keyword arguments apply to a section (here and in the docking config)."""
    if isinstance(base, dict) and isinstance(new, Mapping):
        out = dict(base)
        for k, v in new.items():
            out[k] = merge_overrides(base[k], v) if k in base else v
        return out
    return new


# --- documentation ------------------------------------------------------------------------------
def config_tables() -> str:
    """docs/config.md: every section's field table, generated from the declarations (a test
    holds the file equal to it; regenerate with ``python -m formation_env.config``)."""
    sections = [("scenario", ScenarioConfig), ("scenario.orbit", OrbitConfig),
                ("scenario.leader, scenario.follower", Spacecraft),
                ("scenario.perturbations", Perturbations), ("scenario.actuators", ActuatorConfig),
                ("scenario.navigation", NavigationConfig),
                ("scenario.dispersion", DispersionConfig),
                ("task", TaskConfig), ("reward", RewardConfig),
                ("observation", ObservationConfig)]
    out = ["# Configuration reference", "",
           "Generated from the declarations in `formation_env/config.py` and",
           "`formation_env/dynamics/params.py`",
           "(`python -m formation_env.config > docs/config.md`);",
           "`configs/envs/default.yml` lists the same defaults. Units: SI unless a name ends in",
           "`_deg`. `gym.make` keyword arguments are the `scenario` keys and the sections `task`,",
           "`reward`, `observation` (mappings merged key by key).", ""]
    for path, cls in sections:
        out += [f"## `{path}`", "", " ".join((cls.__doc__ or "").split("\n\n")[0].split()), "",
                cls.table(), ""]
    return "\n".join(out)


# --- scenario files ---------------------------------------------------------------------------
def available_scenarios():
    """Names of the scenario files in :data:`SCENARIO_DIR` (sorted)."""
    if not SCENARIO_DIR.is_dir():
        return ["default"]
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yml"))


def load_config(scenario: str | os.PathLike | Mapping | EnvConfig = "default") -> EnvConfig:
    """An :class:`EnvConfig` from a scenario name, a YAML path, a mapping or an EnvConfig.

    A name is looked up as ``<name>.yml`` in :data:`SCENARIO_DIR` (``configs/envs``, or the
    wheel's ``formation_env/scenarios``); ``"default"`` falls back to the dataclass defaults
    when the file is absent.
    """
    if isinstance(scenario, EnvConfig):
        return scenario
    if isinstance(scenario, Mapping):
        return EnvConfig.from_dict(scenario)
    if not isinstance(scenario, str | os.PathLike):
        raise ValueError(f"scenario must be a name, a path, a mapping or an EnvConfig, "
                         f"got {scenario!r}")
    text = os.fspath(scenario)
    is_path = text.endswith((".yml", ".yaml")) or os.sep in text or "/" in text
    path = Path(text) if is_path else SCENARIO_DIR / f"{text}.yml"
    if not path.is_file():
        if not is_path and text == "default":
            return EnvConfig()
        if is_path:
            raise ValueError(f"scenario file {text!r} does not exist")
        raise ValueError(f"unknown scenario {text!r}; available: {available_scenarios()} "
                         f"(files in {SCENARIO_DIR}) or a path to a .yml file")
    text = path.read_bytes()
    key = (os.path.abspath(path), text)
    config = _FILE_CACHE.get(key)
    if config is None:
        config = _parse_scenario_file(path, text)
        if len(_FILE_CACHE) >= 64:
            _FILE_CACHE.clear()
        _FILE_CACHE[key] = config
    return config


#: Parsed scenario files, keyed by (absolute path, the file's bytes): ``gym.make`` would
#: otherwise spend ~95 % of its time parsing the same YAML again (EnvConfig is frozen, so one
#: instance serves every env made from the file; an edited file is parsed anew).
_FILE_CACHE: dict[tuple[str, bytes], EnvConfig] = {}


def _parse_scenario_file(path: Path, text: bytes) -> EnvConfig:
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when the wheel has it
    data = yaml.load(text, Loader=loader) or {}
    if not isinstance(data, Mapping):
        raise ValueError(f"scenario file {path} must hold a mapping, got {type(data).__name__}")
    data = dict(data)
    data.setdefault("name", path.stem)
    try:
        return EnvConfig.from_dict(data)
    except ValueError as err:
        raise ValueError(f"{path.name}: {err}") from None


def make_config(scenario="default", **overrides) -> EnvConfig:
    """:func:`load_config` then :meth:`EnvConfig.replace` -- what ``gym.make`` kwargs do."""
    return load_config(scenario).replace(**overrides)


if __name__ == "__main__":
    print(config_tables(), end="")
