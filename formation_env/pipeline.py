"""The step of every adapter, one object per batch: action map -> actuators -> dynamics ->
sensors -> task.

The stages, per env (row) of a batch:

1. action map: the action clipped to [-1, 1] and mapped by ``sign(a) |a|^k`` to the applied
   command in units of the actuator limits (:func:`formation_env.core.prepare_action`; its
   inverse :func:`formation_env.core.action_of_input`);
2. actuators: ``"ideal"`` (the limits times the command, exactly) or ``"realistic"``
   (:func:`formation_env.realism.actuate`: on-off pulses, thrust error, misalignment, torque
   noise);
3. dynamics: RK4 of the nominal follower, or of the episode's dispersed one;
4. sensors: ``"ideal"`` (the observation of the true state) or ``"navigation"``
   (:func:`formation_env.realism.measure`: bias, noise, delay);
5. task: reward, termination and success, always of the true state.

:class:`Pipeline` is the ideal one: its stages are fused into one compiled call,
:func:`formation_env.core.step_into` (the hot path of every adapter, the default). With any
navigation, actuator or dispersion option on (``scenario.realistic``),
:class:`RealisticPipeline` composes the stages from their own pieces, drawing each env's random
numbers from its own generator (:mod:`formation_env.realism`'s rules); an option left at zero
there is its model with a zero error (the composition stays one, whichever options are on).
:func:`make` picks one for a configuration.

Both have one interface: ``seed(i, generator)`` (env i's models follow its env's generator),
``reset_rows(idx, res)`` (the start Step of envs ``idx`` as the sensors see it), ``step(state,
action, skip)`` (one step of every env) and ``observed(state)`` (the state the current
observations show: what ``plant.state`` publishes). The adapters own their states, step
counters and start-state generators; the single env, the batch of the vector, SB3 and goal
adapters (:class:`formation_env.envs.batch.FormationBatch`) and the multi-follower batch
(:class:`formation_env.multi.batch.MultiBatch`) all step through one of these.
"""

from __future__ import annotations

import numpy as np

from formation_env import core, realism
from formation_env.dynamics import layout as L


class Pipeline:
    """The ideal stages of n envs: one fused compiled call per step, into reused buffers.

    Args:
        params: the core parameters the envs step with (the nominal model, one row shared by
            every env or one row per env).
        n: the number of envs (rows).
    """

    actuators = "ideal"
    sensors = "ideal"

    def __init__(self, params: core.Params, n: int):
        self.params = params
        self.n = n
        self._buffers = core.StepBuffers(n, params.obs_dim)

    def seed(self, i: int, generator: np.random.Generator) -> None:
        """Env i's models draw from a generator spawned from its env's ``generator``: the
        ideal stages draw nothing."""

    def reset_rows(self, idx, res: core.Step) -> core.Step:
        """The start Step ``res`` of envs ``idx`` (row k env idx[k]) as the sensors see it:
        ``res`` itself."""
        return res

    def step(self, state: core.State, action, skip=None) -> core.Step:
        """One step of every env from ``state`` under ``action`` (n, 6), checked as
        :func:`core.step` does (``skip``, a bool mask of the rows about to be reset, changes
        nothing here).

        The Step is :func:`core.step_into` this pipeline's buffers: valid until the next step
        (its state until the one after), so an adapter copies whatever it hands out and never
        keeps a reference to it past the step."""
        return core.step_into(state, action, self.params, self._buffers)

    def observed(self, state: core.State) -> core.State:
        """``state`` (the envs' true state) as the current observations show it: itself."""
        return state


class RealisticPipeline:
    """The stages of n envs with :mod:`formation_env.realism`'s models: each env's generator,
    its episode's draws and the measurement its observation shows. The Steps are fresh.

    Args:
        params: the core parameters the envs step with (the nominal model: one row, or one
            per env).
        n: the number of envs (rows).

    Attributes:
        episode: the current :class:`~formation_env.realism.Episode` of every env (nominal
            until a reset).
        measured: (n, 26) the measured states behind the current observations (None before
            the first reset).
    """

    actuators = "realistic"
    sensors = "navigation"

    def __init__(self, params: core.Params, n: int):
        self.params = params
        self.n = n
        self.delay = params.config.scenario.navigation.delay
        self.rngs: list[np.random.Generator | None] = [None] * n
        self._parents: list[np.random.Generator | None] = [None] * n  # the envs' generators
        self.episode = realism.episode(np.zeros((n, realism.EPISODE_SIZE)), params)
        self.measured: np.ndarray | None = None
        self._latest: np.ndarray | None = None  # the newest measurement (shown next, delayed)

    def seed(self, i: int, generator: np.random.Generator) -> None:
        """Env i's models draw from a generator spawned from its env's ``generator``
        (:func:`formation_env.realism.spawn`, which draws nothing from it), spawned again only
        when that is another generator than the last one (the env was seeded anew)."""
        if generator is not self._parents[i]:
            self._parents[i] = generator
            self.rngs[i] = realism.spawn(generator)

    def _noise(self, rows) -> np.ndarray:
        noise = np.zeros((self.n, realism.NOISE_SIZE))
        for i in rows:
            noise[i] = self.rngs[i].standard_normal(realism.NOISE_SIZE)
        return noise

    def reset_rows(self, idx, res: core.Step) -> core.Step:
        """Start the episodes of envs ``idx`` (whose start Step ``res`` holds, row k env
        idx[k]): draw their episodes and measure their start states; ``res`` with the measured
        observation."""
        idx = list(idx)
        draws = self.episode.draws.copy()
        for i in idx:
            draws[i] = realism.draw_episode(self.rngs[i])
        self.episode = realism.episode(draws, self.params)
        noise = self._noise(idx)[idx]
        m = realism.measure(res.state.x, self.episode.bias[idx], noise, self.params)
        if self.measured is None:
            self.measured = np.zeros((self.n, L.STATE_SIZE))
            self._latest = np.zeros((self.n, L.STATE_SIZE))
        self.measured[idx] = m
        self._latest[idx] = m
        obs = core.observe(m, res.state.target, res.state.t, self.params)
        return res._replace(observation=obs)

    def step(self, state: core.State, action, skip=None) -> core.Step:
        """One step of every env (``action`` (n, 6), checked as :func:`core.step` does; rows in
        the bool mask ``skip`` draw no noise: they are about to be reset)."""
        p = self.params
        a = core.check_action(action, self.n)
        applied, nominal = np.empty((self.n, 6)), np.empty((self.n, 6))
        if core.prepare_action(a, p.action_scale, p.action_exponent, applied, nominal):
            raise ValueError(core.nonfinite_action_message(a))
        rows = range(self.n) if skip is None else np.flatnonzero(~skip)
        noise = self._noise(rows)
        cmd, U = realism.actuate(applied, self.episode, noise, p)
        res = core.step_given_input(state, cmd, U, p, self.episode.model)
        m = realism.measure(res.state.x, self.episode.bias, noise, p)
        if self.delay:
            self.measured, self._latest = self._latest, m
        else:
            self.measured = self._latest = m
        obs = core.observe(self.measured, res.state.target, res.state.t, p)
        return res._replace(observation=obs)

    def observed(self, state: core.State) -> core.State:
        """``state`` (the envs' true state) as the current observations show it: its x the
        measured states (:attr:`measured`)."""
        return state._replace(x=self.measured)


def make(params: core.Params, n: int) -> Pipeline | RealisticPipeline:
    """The pipeline of n envs of ``params``' configuration: a :class:`RealisticPipeline` when a
    navigation, actuator or dispersion option is on, else the fused :class:`Pipeline`."""
    cls = RealisticPipeline if realism.enabled(params.config) else Pipeline
    return cls(params, n)
