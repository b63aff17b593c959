"""FormationMulti6DOF: one leader and n followers as a PettingZoo ``ParallelEnv``.

Built by :func:`formation_env.multi.parallel_env` (see its docstring for the arguments); the
coupling terms are defined in :mod:`formation_env.multi.formation`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from formation_env import core
from formation_env.config import make_config
from formation_env.envs.spec import AdapterSpec, Plant, generator
from formation_env.multi import formation as F
from formation_env.multi.batch import Coupling, MultiBatch, MultiStep


class FormationMultiEnv(ParallelEnv):
    """n followers of one leader (rows of one core batch); see :func:`formation_env.multi.
    parallel_env`."""

    metadata: ClassVar[dict[str, Any]] = {"name": "formation_multi_6dof_v0", "render_modes": []}

    def __init__(self, scenario="default", formation="triangle", n_followers=None,
                 neighbours=None, collision_radius=2.0, separation_radius=10.0,
                 separation_weight=1.0, neighbour_scale=10.0, render_mode=None, **overrides):
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.render_mode = None
        self.config = make_config(scenario, **overrides)
        if self.config.task.randomize_target:
            raise ValueError("task.randomize_target must be False: the formation sets the "
                             "targets")
        self.geometry = geom = F.make_geometry(formation, n_followers)
        n = geom.n
        k = min(2, n - 1) if neighbours is None else neighbours
        if not core._is_int(k) or not 0 <= k <= n - 1:
            raise ValueError(f"neighbours must be an int in [0, n_followers - 1 = {n - 1}], "
                             f"got {core._short(k)}")
        self.coupling = Coupling(
            int(k), _positive(collision_radius, "collision_radius", "m"),
            _positive(separation_radius, "separation_radius", "m"),
            _positive(separation_weight, "separation_weight", "", zero=True),
            _positive(neighbour_scale, "neighbour_scale", "m"))
        self.neighbours, self.collision_radius, self.separation_radius = self.coupling[:3]
        self.separation_weight, self.neighbour_scale = self.coupling[3:]
        F.check_separated(geom.start, self.collision_radius, "formation start")
        F.check_separated(geom.target, self.collision_radius, "formation target")
        self.adapter_spec = spec = AdapterSpec(self.config)
        self._p = spec.core_params
        self._batch = MultiBatch(spec, geom, self.coupling)
        self.possible_agents = [f"follower_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        clip = float(self._p.coef[core.K.O_CLIP])
        low, high = spec.observation_space.low, spec.observation_space.high
        extra = np.full(self.neighbours * F.NEIGHBOUR_FEATURES, clip, dtype=np.float32)
        self._obs_space = spaces.Box(np.concatenate([low, -extra]),
                                     np.concatenate([high, extra]), dtype=np.float32)
        self._act_spaces = {a: spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
                            for a in self.possible_agents}
        self._obs_spaces = {a: self._obs_space for a in self.possible_agents}
        self._started = False

    # --- spaces ------------------------------------------------------------------------------
    def observation_space(self, agent):
        """The agent's observation Box (the same object at every call)."""
        return self._obs_spaces[self._check_agent(agent)]

    def action_space(self, agent):
        """The agent's action Box (the same object at every call)."""
        return self._act_spaces[self._check_agent(agent)]

    def _check_agent(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {core._short(agent)}; agents: {self.possible_agents}")
        return agent

    # --- model interface ---------------------------------------------------------------------
    @property
    def plant(self) -> Plant:
        """The followers' physical model and state, one row per follower in
        ``possible_agents`` order (:class:`~formation_env.envs.spec.Plant`)."""
        if not self._started:
            raise RuntimeError("call reset() before using the environment's state")
        return self.adapter_spec.plant(self._batch.state)

    # --- PettingZoo API ----------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        """Start an episode: ``seed`` an int >= 0 or None (the generator as the single env's);
        ``options`` None or a dict (accepted for the PettingZoo API; no option is read)."""
        seed = core.check_seed(seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        rng = getattr(self, "_rng", None)
        if seed is not None or rng is None:
            rng, _ = generator(seed)
            self._rng = rng
        out = self._batch.reset([0], [rng])
        self._started = True
        self.agents = list(self.possible_agents)
        return self._observations(out), self._infos(out)

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("the episode has ended (or reset() was not called): call reset()")
        out = self._batch.step(self._check_actions(actions))
        agents = self.possible_agents
        result = (self._observations(out),
                  {a: float(out.reward[i]) for i, a in enumerate(agents)},
                  {a: bool(out.terminated[i]) for i, a in enumerate(agents)},
                  {a: bool(out.truncated[i]) for i, a in enumerate(agents)}, self._infos(out))
        if out.ended[0]:
            self.agents = []
        return result

    def close(self):
        """Nothing to release."""

    def render(self):
        """No rendering (``render_mode`` is None)."""
        return None

    # --- helpers -----------------------------------------------------------------------------
    def _check_actions(self, actions) -> np.ndarray:
        """The actions dict as a float64 (n, 6) array, rows in ``possible_agents`` order, or
        ValueError / TypeError naming the agent and what is wrong."""
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions must be a dict {{agent: action (6,)}} for agents "
                            f"{self.agents}, got {type(actions).__name__}")
        unknown = [k for k in actions if k not in self._index]
        missing = [k for k in self.agents if k not in actions]
        if unknown or missing:
            raise ValueError(f"actions must have exactly the keys {self.agents}; unknown "
                             f"{core._short(unknown)}, missing {missing}")
        a = np.empty((len(self.possible_agents), 6))
        for agent, value in actions.items():
            try:
                row = core.check_action(value, 1, single=True)
            except ValueError as e:
                raise ValueError(f"actions[{agent!r}]: {e}") from None
            if not np.isfinite(row).all():
                raise ValueError(f"actions[{agent!r}]: {core.nonfinite_action_message(row)}")
            a[self._index[agent]] = row[0]
        return a

    def _observations(self, out: MultiStep):
        return {a: out.observation[i] for i, a in enumerate(self.possible_agents)}

    def _infos(self, out: MultiStep):
        return dict(zip(self.possible_agents, self._batch.infos(out)))


def _positive(value, name, unit, zero=False):
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    if not ok or not np.isfinite(value) or value < 0 or (value == 0 and not zero):
        bound = ">= 0" if zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}{' ' + unit if unit else ''}, "
                         f"got {core._short(value)}")
    return float(value)
