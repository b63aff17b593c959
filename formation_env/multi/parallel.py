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

from formation_env import core, validation
from formation_env.envs.spec import Plant, generator
from formation_env.multi.batch import MultiStep, make_batch


class FormationMultiEnv(ParallelEnv):
    """n followers of one leader (rows of one core batch); see :func:`formation_env.multi.
    parallel_env`."""

    metadata: ClassVar[dict[str, Any]] = {"name": "formation_multi_6dof_v0",
                                          "render_modes": ["rgb_array", "human"], "render_fps": 10,
                                          "is_parallelizable": True}

    def __init__(self, render_mode=None, **kwargs):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.render_mode = render_mode
        self._histories: list | None = None
        self._renderers: list | None = None
        self._batch = batch = make_batch(1, **kwargs)
        self.config, self.adapter_spec, self.geometry = batch.spec.config, batch.spec, batch.geom
        self.coupling = c = batch.coupling
        for name in c._fields:  # neighbours, collision_radius, ... (the keyword arguments)
            setattr(self, name, getattr(c, name))
        n = batch.n
        self.possible_agents = [f"follower_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._obs_spaces = {a: batch.observation_space for a in self.possible_agents}
        self._act_spaces = {a: spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)
                            for a in self.possible_agents}
        self._started = False
        self._rng: np.random.Generator | None = None

    # --- spaces ------------------------------------------------------------------------------
    def observation_space(self, agent):
        """The agent's observation Box (the same object at every call)."""
        return self._obs_spaces[self._check_agent(agent)]

    def action_space(self, agent):
        """The agent's action Box (the same object at every call)."""
        return self._act_spaces[self._check_agent(agent)]

    def _check_agent(self, agent):
        if agent not in self._index:
            raise ValueError(f"unknown agent {validation.short(agent)}; "
                             f"agents: {self.possible_agents}")
        return agent

    # --- model interface ---------------------------------------------------------------------
    @property
    def plant(self) -> Plant:
        """The followers' physical model and state, one row per follower in
        ``possible_agents`` order (:class:`~formation_env.envs.spec.Plant`; with
        ``scenario.navigation`` the measured states, as the single env's)."""
        if not self._started:
            raise RuntimeError("call reset() before using the environment's state")
        return self.adapter_spec.plant(self._batch.pipeline.observed(self._batch.state))

    # --- PettingZoo API ----------------------------------------------------------------------
    def reset(self, seed=None, options=None):
        """Start an episode: ``seed`` an int >= 0 or None (the generator as the single env's);
        ``options`` None or a dict (accepted for the PettingZoo API; no option is read)."""
        seed = core.check_seed(seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        if seed is not None or self._rng is None:
            self._rng = generator(seed)[0]
        out = self._batch.reset([0], [self._rng])
        self._started = True
        self.agents = list(self.possible_agents)
        if self.render_mode is not None:
            from formation_env.render import RenderHistory

            self._histories = [RenderHistory() for _ in self.possible_agents]
            self._record(out)
        return self._observations(out), self._infos(out)

    def step(self, actions):
        """One step of every follower: ``actions`` a dict {agent: action (6,)} with exactly the
        live agents' keys; returns PettingZoo's (observations, rewards, terminations,
        truncations, infos), after which ``agents`` is empty when the episode ended."""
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
        if self._histories is not None:
            self._record(out)
        if self.render_mode == "human":
            self.render()
        return result

    def close(self):
        """Close the renderers and the window (if any)."""
        for r in self._renderers or ():
            r.close()
        self._renderers = None

    def render(self):
        """With ``render_mode="rgb_array"``: the frame (n * 320, 640, 3) uint8 of the episode
        so far, one :class:`formation_env.render.FormationRenderer` panel per follower (in
        ``possible_agents`` order, top to bottom): its LVLH path, body and desired axes, its
        target and its error histories, as the single env's frames. ``"human"``: that frame
        shown in a pyplot window (after every step too), None returned. None (with
        Gymnasium's warning) without a render mode; before ``reset()`` the panels are
        empty."""
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("You are calling render method without specifying any render "
                                  "mode: set it at creation, e.g. parallel_env(render_mode="
                                  "\"rgb_array\")")
            return None
        from formation_env.render import FormationRenderer

        n = len(self.possible_agents)
        if self._renderers is None:
            self._renderers = [FormationRenderer(self.config, size=(640, 320)) for _ in range(n)]
            if self.render_mode == "human":  # the last one only shows the tiled frame
                self._renderers.append(FormationRenderer(self.config, human=True,
                                                         size=(640, 320 * n)))
        histories = self._histories or [[] for _ in range(n)]
        dt = self.config.scenario.dt
        frame = np.concatenate([r.draw(h, dt) for r, h in zip(self._renderers, histories)],
                               axis=0)
        if self.render_mode == "human":
            self._renderers[n]._show(frame)
            return None
        return frame

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_renderers"] = None
        return d

    def _record(self, out: MultiStep) -> None:
        """Append each follower's step to its render history."""
        st, rec = out.res.state, out.res.record
        for i, h in enumerate(self._histories):
            h.append((st.x[i].copy(), st.target[i].copy(), rec[i, core.R_POS_ERR],
                      rec[i, core.R_ATT_ERR]))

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
                             f"{validation.short(unknown)}, missing {missing}")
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
