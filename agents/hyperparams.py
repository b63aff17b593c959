"""Hyperparameters: ``configs/<algo>.yml`` keyed by env id (rl-baselines3-zoo's schema).

A config file holds one mapping per env id and an optional ``default`` mapping; the env's own
block is laid over ``default`` (YAML anchors and ``<<: *default`` merges work as well)::

    default:
      n_timesteps: 100000
      policy: MlpPolicy
      policy_kwargs: {net_arch: [64, 64]}     # a real YAML mapping: nothing is eval'ed
    Formation6DOF-v0:
      learning_rate: 1.0e-3

Keys are the zoo's training keys (:data:`ZOO_KEYS`) and the keyword arguments of the algorithm's
constructor; any other key raises a ``ValueError`` that names it. Values the zoo writes as
Python code are written as data here:

* ``learning_rate``, ``clip_range``: a number or ``lin_<number>`` (linear decay to 0);
* ``policy_kwargs``: a mapping; ``activation_fn`` and ``optimizer_class`` by name (``relu``,
  ``tanh``, ``nn.ReLU``, ``Adam``, ...), ``net_arch`` a list or a ``{pi: [...], qf: [...]}``
  mapping;
* ``train_freq``: an integer or ``[n, step|episode]``;
* ``normalize``: ``true``/``false`` or a mapping of ``VecNormalize`` keyword arguments;
* ``noise_type`` (``normal`` or ``ornstein-uhlenbeck``) with ``noise_std`` for off-policy
  exploration noise;
* ``env_kwargs`` (an extension of the zoo's schema, which has them on the command line only):
  keyword arguments of the env that this algorithm's recipe needs, e.g. SAC's cubic action map
  ``{actuators: {action_exponent: 3}}``; ``--env-kwargs`` on the command line (and an
  ``env_kwargs`` given with ``-params``) is merged over them section by section;
* ``replay_buffer_class`` and ``policy_kwargs.features_extractor_class`` by name
  (:data:`NAMED_CLASSES`: ``HerReplayBuffer``, ``FormationHerReplayBuffer``,
  ``GoalFeaturesExtractor``), e.g. SAC + HER on ``FormationGoal6DOF-v0``;
* ``residual`` (also an extension): ``{controller: pd, scale: 0.2}`` makes the action a
  correction to a model-based controller's command (:mod:`agents.residual`);
* ``eval_episodes`` (also an extension): episodes per training evaluation, which the stopping
  rule reads, where ``--eval-episodes`` is not given (default 20).

A block keyed ``<env id>@<scenario>`` (an extension too; the zoo ignores it) is the recipe of
that named scenario: ``train.py --env-kwargs scenario:fuel`` takes the
``Formation6DOF-v0@fuel`` block, laid over ``default``, instead of the env id's block (whose
``env_kwargs`` tune the default task and would override the scenario's own settings); a
scenario without a block of its own takes the env id's.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import numpy as np
import yaml

#: Keys of the zoo's schema that are not constructor arguments of the algorithm.
ZOO_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "noise_type", "noise_std",
            "env_kwargs", "residual", "eval_episodes")

#: Keys the zoo knows that this trainer does not implement (a clear error instead of silence).
UNSUPPORTED_ZOO_KEYS = ("frame_stack", "env_wrapper", "vec_env_wrapper", "callback")


def _recipe_dir() -> Path:
    """The packaged ``agents/recipes`` (a wheel install) if present, else the repository's
    ``configs`` (a source tree or an editable install)."""
    here = Path(__file__).resolve().parent
    packaged = here / "recipes"
    return packaged if packaged.is_dir() else here.parent / "configs"


#: Folder of the shipped recipes ``<algo>.yml``: ``configs`` at the repository root, the one copy
#: that is edited; a wheel carries it as ``agents/recipes`` (pyproject.toml's package-dir).
CONFIG_DIR = _recipe_dir()

_ACTIVATIONS = {
    "relu": "ReLU",
    "tanh": "Tanh",
    "elu": "ELU",
    "leaky_relu": "LeakyReLU",
    "gelu": "GELU",
    "silu": "SiLU",
    "sigmoid": "Sigmoid",
}


def parse_key_values(pairs: list[str] | None, what: str = "argument") -> dict[str, Any]:
    """``["key:value", ...]`` -> ``{key: yaml.safe_load(value)}`` (split at the first colon).

    ``policy_kwargs:"{net_arch: [32, 32]}"`` gives a nested mapping; nothing is eval'ed.
    """
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition(":")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"{what} {pair!r} must be written key:value")
        try:
            out[key] = yaml.safe_load(value) if value.strip() else None
        except yaml.YAMLError as err:
            raise ValueError(f"{what} {key}: cannot parse value {value!r} as YAML: {err}") from err
    return out


def config_path(algo: str, config_dir: Path | str | None = None) -> Path:
    return Path(config_dir or CONFIG_DIR) / f"{algo}.yml"


def search_space_path(algo: str, config_dir: Path | str | None = None) -> Path:
    """``configs/search/<algo>.yml``: the search space of ``train.py --optimize``."""
    return Path(config_dir or CONFIG_DIR) / "search" / f"{algo}.yml"


def load_hyperparams(
    algo: str, env_id: str, config_dir: Path | str | None = None, path: Path | str | None = None,
    scenario: str | None = None,
) -> dict[str, Any]:
    """The hyperparameters of ``algo`` for ``env_id``: the env's block over ``default``; with a
    named ``scenario`` that has a block ``<env_id>@<scenario>``, that block instead."""
    path = Path(path) if path else config_path(algo, config_dir)
    if not path.is_file():
        raise FileNotFoundError(f"no hyperparameter file for algo {algo!r}: {path} is missing")
    return _env_block(path, env_id, scenario)


def load_search_space(
    algo: str, env_id: str, config_dir: Path | str | None = None, path: Path | str | None = None
) -> dict[str, Any]:
    """The search space of ``algo`` for ``env_id`` (same layout as a recipe: the env's block over
    ``default``); its entries are read by :mod:`agents.tune`."""
    path = Path(path) if path else search_space_path(algo, config_dir)
    if not path.is_file():
        raise FileNotFoundError(
            f"no search space for algo {algo!r}: {path} is missing (write one like "
            f"{search_space_path('sac', config_dir)}, or pass --search-space FILE)")
    return _env_block(path, env_id)


def scenario_block(env_id: str, scenario: str) -> str:
    """The key of the recipe block of a named scenario: ``<env_id>@<scenario>``."""
    return f"{env_id}@{scenario}"


def _env_block(path: Path, env_id: str, scenario: str | None = None) -> dict[str, Any]:
    """The ``env_id`` block of a file keyed by env id (or the ``<env_id>@<scenario>`` block
    when there is one), laid over its ``default`` block."""
    with open(path) as f:
        blocks = yaml.safe_load(f) or {}
    if not isinstance(blocks, dict):
        raise ValueError(f"{path}: the top level must map env ids to hyperparameters")
    if isinstance(scenario, str) and scenario_block(env_id, scenario) in blocks:
        env_id = scenario_block(env_id, scenario)
    if env_id not in blocks and "default" not in blocks:
        raise ValueError(
            f"{path}: no block for env {env_id!r} and no 'default' block "
            f"(blocks: {sorted(blocks)})"
        )
    merged = dict(blocks.get("default") or {})
    merged.update(blocks.get(env_id) or {})
    return merged


def allowed_keys(algo_class) -> set[str]:
    """The keys a config may set for ``algo_class``: the zoo's keys and the constructor's."""
    params = inspect.signature(algo_class.__init__).parameters
    ctor = {k for k in params if k not in ("self", "env", "policy", "args", "kwargs")}
    return ctor | set(ZOO_KEYS)


def validate(hyperparams: dict[str, Any], algo: str, algo_class, source: str = "config") -> None:
    """Raise ``ValueError`` naming every key ``algo_class`` cannot take."""
    allowed = allowed_keys(algo_class)
    for key in hyperparams:
        if key in UNSUPPORTED_ZOO_KEYS:
            raise ValueError(f"{source}: hyperparameter {key!r} (a zoo key) is not supported here")
        if key not in allowed:
            raise ValueError(
                f"{source}: unknown hyperparameter {key!r} for {algo}; allowed: "
                f"{', '.join(sorted(allowed))}"
            )
    for key in ("env_kwargs",):
        if key in hyperparams and not isinstance(hyperparams[key], dict | type(None)):
            raise ValueError(f"{source}: {key} must be a YAML mapping, got {hyperparams[key]!r}")
    if "policy_kwargs" in hyperparams and not isinstance(
        hyperparams["policy_kwargs"], dict | type(None)
    ):
        raise ValueError(
            f"{source}: policy_kwargs must be a YAML mapping (strings are not eval'ed), "
            f"got {hyperparams['policy_kwargs']!r}"
        )


def set_dotted(hyperparams: dict[str, Any], dotted: str, value) -> None:
    """Set ``hyperparams[a][b][c] = value`` for ``dotted = "a.b.c"``, copying each mapping on the
    way (the caller's nested mappings are not changed) and creating missing ones; a non-mapping
    on the way is a ``ValueError`` naming the path."""
    keys = dotted.split(".")
    node = hyperparams
    for depth, key in enumerate(keys[:-1]):
        child = node.get(key)
        if child is None:
            child = {}
        elif not isinstance(child, dict):
            raise ValueError(f"{dotted}: {'.'.join(keys[:depth + 1])} is {child!r}, not a mapping")
        node[key] = child = dict(child)
        node = child
    node[keys[-1]] = value


def merge_env_kwargs(base: dict | None, over: dict | None) -> dict:
    """``over`` laid over ``base``; a mapping value (a config section) is merged key by key."""
    out = dict(base or {})
    for key, value in (over or {}).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out


def linear_schedule(initial: float):
    """Linear decay from ``initial`` to 0 over training (SB3's progress_remaining 1 -> 0)."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    schedule.initial = initial  # readable in saved models
    return schedule


def _schedule(value, key):
    if isinstance(value, str):
        if value.startswith("lin_"):
            return linear_schedule(float(value[4:]))
        try:
            return float(value)
        except ValueError:
            raise ValueError(f"{key} must be a number or 'lin_<number>', got {value!r}") from None
    return value


def _torch_class(name, key, module_name):
    import torch

    module = torch.nn if module_name == "nn" else torch.optim
    if not isinstance(name, str):
        raise ValueError(f"policy_kwargs.{key} must be a class name string, got {name!r}")
    short = name.split(".")[-1]
    short = _ACTIVATIONS.get(short.lower(), short) if module_name == "nn" else short
    cls = getattr(module, short, None)
    if not inspect.isclass(cls):
        raise ValueError(f"policy_kwargs.{key}: {name!r} is not a torch.{module_name} class")
    return cls


#: Classes a recipe may name as strings: ``replay_buffer_class`` and
#: ``policy_kwargs.features_extractor_class`` (module, attribute).
NAMED_CLASSES = {
    "replay_buffer_class": {
        "HerReplayBuffer": ("stable_baselines3", "HerReplayBuffer"),
        "FormationHerReplayBuffer": ("agents.goal", "FormationHerReplayBuffer"),
    },
    "features_extractor_class": {
        "GoalFeaturesExtractor": ("agents.goal", "GoalFeaturesExtractor"),
    },
}


def named_class(key: str, name):
    """The class a recipe names for ``key`` (:data:`NAMED_CLASSES`); a class is returned as it
    is; an unknown name is a ``ValueError`` listing the known ones."""
    if not isinstance(name, str):
        return name
    known = NAMED_CLASSES[key]
    if name not in known:
        raise ValueError(f"{key} must be one of {sorted(known)}, got {name!r}")
    import importlib

    module, attr = known[name]
    return getattr(importlib.import_module(module), attr)


def build_policy_kwargs(policy_kwargs: dict | None) -> dict:
    """Turn the YAML ``policy_kwargs`` mapping into SB3's (class names -> torch classes)."""
    out = dict(policy_kwargs or {})
    if "features_extractor_class" in out:
        out["features_extractor_class"] = named_class("features_extractor_class",
                                                      out["features_extractor_class"])
    if "activation_fn" in out:
        out["activation_fn"] = _torch_class(out["activation_fn"], "activation_fn", "nn")
    if "optimizer_class" in out:
        out["optimizer_class"] = _torch_class(out["optimizer_class"], "optimizer_class", "optim")
    if isinstance(out.get("net_arch"), dict):
        out["net_arch"] = {k: list(v) for k, v in out["net_arch"].items()}
    return out


def _action_noise(noise_type, noise_std, n_actions, n_envs):
    from stable_baselines3.common.noise import (
        NormalActionNoise,
        OrnsteinUhlenbeckActionNoise,
        VectorizedActionNoise,
    )

    mean, sigma = np.zeros(n_actions), float(noise_std) * np.ones(n_actions)
    if noise_type == "normal":
        noise = NormalActionNoise(mean, sigma)
    elif noise_type == "ornstein-uhlenbeck":
        noise = OrnsteinUhlenbeckActionNoise(mean, sigma)
    else:
        raise ValueError(f"noise_type must be 'normal' or 'ornstein-uhlenbeck', got {noise_type!r}")
    return VectorizedActionNoise(noise, n_envs) if n_envs > 1 else noise


def split(hyperparams: dict[str, Any], n_actions: int | None = None):
    """Split validated hyperparameters into (zoo settings, algorithm keyword arguments).

    The zoo settings are ``n_timesteps``, ``policy``, ``n_envs``, ``normalize`` (as a dict of
    VecNormalize kwargs or None); the algorithm kwargs are ready for the constructor
    (schedules, torch classes, action noise built).
    """
    hp = dict(hyperparams)
    settings = {
        "n_timesteps": int(float(hp.pop("n_timesteps", 100_000))),
        "policy": hp.pop("policy", "MlpPolicy"),
        "n_envs": int(hp.pop("n_envs", 1)),
        "normalize": hp.pop("normalize", False),
    }
    norm = settings["normalize"]
    if norm is True:
        settings["normalize"] = {}
    elif norm is False or norm is None:
        settings["normalize"] = None
    elif not isinstance(norm, dict):
        raise ValueError(f"normalize must be true, false or a mapping, got {norm!r}")
    hp.pop("env_kwargs", None)  # the env's, applied where the env is made (train.prepare)
    hp.pop("residual", None)  # likewise (agents.residual)
    hp.pop("eval_episodes", None)  # train.py's training evaluations (--eval-episodes)
    noise_type, noise_std = hp.pop("noise_type", None), hp.pop("noise_std", None)
    if noise_type is not None:
        if n_actions is None:
            raise ValueError("noise_type needs the action dimension")
        hp["action_noise"] = _action_noise(
            noise_type, noise_std or 0.1, n_actions, settings["n_envs"]
        )
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in hp:
            hp[key] = _schedule(hp[key], key)
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    if "policy_kwargs" in hp:
        hp["policy_kwargs"] = build_policy_kwargs(hp["policy_kwargs"])
    if "replay_buffer_class" in hp:
        hp["replay_buffer_class"] = named_class("replay_buffer_class", hp["replay_buffer_class"])
        n_step_her(hp)
    return settings, hp


def n_step_her(hp: dict) -> None:
    """``n_steps`` with ``replay_buffer_class: FormationHerReplayBuffer``: SB3 ignores the
    algorithm's ``n_steps`` beside a custom buffer class (and has no n-step Dict buffer), so
    it goes into the buffer's kwargs with the algorithm's ``gamma`` (the buffer discounts the
    n rewards; a ``gamma`` given there must be the algorithm's)."""
    from agents.goal import FormationHerReplayBuffer

    if hp["replay_buffer_class"] is not FormationHerReplayBuffer or hp.get("n_steps", 1) == 1:
        return
    kwargs = dict(hp.get("replay_buffer_kwargs") or {})
    n_steps, gamma = hp.pop("n_steps"), hp.get("gamma", 0.99)
    for key, value in (("n_steps", n_steps), ("gamma", gamma)):
        if key in kwargs and kwargs[key] != value:
            raise ValueError(f"replay_buffer_kwargs.{key} = {kwargs[key]!r} differs from the "
                             f"{key} = {value!r} of the recipe; give it once (n_steps, gamma)")
    hp["replay_buffer_kwargs"] = {**kwargs, "n_steps": n_steps, "gamma": gamma}
