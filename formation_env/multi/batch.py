"""m formations of n followers as one core batch (rows g * n + i): the stepping logic shared by
the PettingZoo env (m = 1) and the SB3 VecEnv (one row per follower, parameter sharing).

The rules (per formation g, independent of the others): the observation, reward and episode
end of :func:`formation_env.multi.parallel_env`'s docstring.

The rows step through one :mod:`formation_env.pipeline` (the fused ideal step, or with
``scenario="realistic"`` each follower's own navigation, actuator and dispersion models); the
coupling terms are applied to its result. They follow the single env's rule: what a follower
observes (its neighbours' features, the avoidance field's v_a and the guidance errors it
changes) comes from the measured states, what it is paid and what ends the episode (the
separation term, the avoidance correction of the velocity term, the collisions) from the true
ones.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from gymnasium import spaces

from formation_env import core, pipeline, validation
from formation_env.config import make_config
from formation_env.dynamics import layout as L
from formation_env.envs.spec import TASK_LIMIT, AdapterSpec
from formation_env.multi import formation as F

#: The velocity guidance errors' columns of the core observation (the target is never
#: randomised here, so the groups after it sit OBS_TARGET earlier).
_V_GUIDE = slice(core.O_V_GUIDE.start - core.OBS_TARGET, core.O_V_GUIDE.stop - core.OBS_TARGET)
_V_GUIDE_FINE = slice(core.O_V_GUIDE_FINE.start - core.OBS_TARGET,
                      core.O_V_GUIDE_FINE.stop - core.OBS_TARGET)

#: The termination cause of the followers in a collision with each other.
FOLLOWER_COLLISION = "follower_collision"


class Coupling(NamedTuple):
    """The coupling settings (see :func:`formation_env.multi.parallel_env`): k, and the
    collision radius [m], separation radius [m], separation weight, neighbour scale [m],
    whether the observation ends with the follower's one-hot index, and the avoidance field's
    speed [m/s] (0: off) and radius [m]."""

    neighbours: int
    collision_radius: float
    separation_radius: float
    separation_weight: float
    neighbour_scale: float
    agent_indicator: bool = False
    avoidance_speed: float = 0.0
    avoidance_radius: float = 20.0


class MultiStep(NamedTuple):
    """One step (or reset) of m formations, rows g * n + i.

    Attributes:
        res: the core's :class:`~formation_env.core.Step` of the rows.
        observation: (m n, obs_dim + 6 k [+ 3] [+ n]) float32.
        reward: (m n,) float64 (core reward + separation term + avoidance correction +
            collision penalty).
        terminated, truncated: (m n,) bool; ended: (m,) bool, the formations whose episode
            ended (every row of one is terminated or truncated).
        separation: (m n,) the separation term; min_separation: (m n,) [m] (inf for n = 1).
        avoidance: (m n,) the change of the velocity term by the avoidance field (0 when off).
        hit: (m n,) bool, in a follower collision; collided: (m,) bool.
    """

    res: core.Step
    observation: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    ended: np.ndarray
    separation: np.ndarray
    min_separation: np.ndarray
    avoidance: np.ndarray
    hit: np.ndarray
    collided: np.ndarray


class MultiBatch:
    """The state and rules of m formations of ``geom`` (see the module docstring); built by
    :func:`make_batch`. ``observation_space``: one follower's."""

    def __init__(self, spec: AdapterSpec, geom: F.Geometry, coupling: Coupling, m: int = 1):
        self.spec, self.geom, self.coupling, self.m = spec, geom, coupling, m
        self.n = geom.n
        self.params = p = spec.core_params
        self.pipeline = pipeline.make(p, m * self.n)
        extra = np.full(coupling.neighbours * F.NEIGHBOUR_FEATURES, p.coef[core.K.O_CLIP],
                        dtype=np.float32)
        low, high = spec.observation_space.low, spec.observation_space.high
        low, high = [low, -extra], [high, extra]
        if coupling.avoidance_speed > 0.0:  # v_a / observation.velocity_scale, clipped
            clip = np.full(3, p.coef[core.K.O_CLIP], dtype=np.float32)
            low.append(-clip)
            high.append(clip)
        #: (n, n) float32, row i the one-hot index of follower i (the agent indicator), or None
        self.indicator = np.eye(self.n, dtype=np.float32) if coupling.agent_indicator else None
        if self.indicator is not None:
            low.append(np.zeros(self.n, np.float32))
            high.append(np.ones(self.n, np.float32))
        self.observation_space = spaces.Box(np.concatenate(low), np.concatenate(high),
                                            dtype=np.float32)
        self.state: core.State | None = None
        self.steps = np.zeros(m, dtype=np.int64)

    def reset(self, groups, rngs) -> MultiStep:
        """Start formations ``groups`` (indices) anew, formation groups[j] drawn from rngs[j]
        (its followers' models from generators spawned from it, follower i's the i-th, when it
        is a new generator); returns their rows' :class:`MultiStep` (rows in group order)."""
        groups = np.asarray(groups, dtype=np.int64)
        rows = (groups[:, None] * self.n + np.arange(self.n)).ravel()
        for formation_rows, rng in zip(rows.reshape(-1, self.n), rngs):
            for row in formation_rows:
                self.pipeline.seed(row, rng)
        starts = [F.start_state(g, self.params, self.geom) for g in rngs]
        st = core.State(*(np.concatenate(parts) for parts in zip(*starts)))
        res = self.pipeline.reset_rows(rows, core.evaluate_initial(st, self.params))
        if self.state is None or len(groups) == self.m:
            assert np.array_equal(groups, np.arange(self.m)), "a full reset starts all in order"
            self.state = res.state
        else:
            for name, new in zip(core.State._fields, res.state):
                getattr(self.state, name)[rows] = new
        self.steps[groups] = 0
        zeros = np.zeros(len(groups) * self.n, dtype=np.bool_)
        return self._evaluate(res, res.reward, zeros, zeros, np.zeros(len(groups), np.bool_),
                              self._observed(res, rows))

    def step(self, actions: np.ndarray) -> MultiStep:
        """One step of every formation; ``actions`` (m n, 6) checked and finite."""
        res = self.pipeline.step(self.state, actions)
        self.state = res.state
        self.steps += 1
        return self._evaluate(res, res.reward, None, None, None,
                              self._observed(res, slice(None)))

    def _observed(self, res, rows) -> np.ndarray:
        """The states (rows of ``res``) the observations of rows ``rows`` show, the batch's
        state just updated: ``res.state.x`` itself with ideal sensors."""
        seen = self.pipeline.observed(self.state)
        return res.state.x if seen is self.state else seen.x[rows]

    def _evaluate(self, res, core_reward, terminated, truncated, ended, observed) -> MultiStep:
        """The :class:`MultiStep` of the core Step ``res`` whose rows' observations show the
        states ``observed`` (``res.state.x`` itself, or the measured states)."""
        c, m, n = self.coupling, len(res.reward) // self.n, self.n
        x = res.state.x.reshape(m, n, L.STATE_SIZE)
        d = F.pair_distances(x[..., L.P])
        if observed is res.state.x:
            xo, do = x, d
        else:
            xo = observed.reshape(m, n, L.STATE_SIZE)
            do = F.pair_distances(xo[..., L.P])
        sep = F.separation_term(d, c.separation_radius, c.separation_weight).ravel()
        nb = F.neighbour_features(xo, do, c.neighbours, c.neighbour_scale,
                                  float(self.params.coef[core.K.O_VEL]),
                                  float(self.params.coef[core.K.O_CLIP])).reshape(m * n, -1)
        parts = [res.observation, nb]
        avoid = np.zeros(m * n)
        reward = core_reward + sep
        if c.avoidance_speed > 0.0:
            avoid, va = self._avoidance(res, (x, d), (xo, do), parts[0])
            reward = reward + avoid
            parts.append(np.clip(va / self.params.coef[core.K.O_VEL], -self.params.coef[
                core.K.O_CLIP], self.params.coef[core.K.O_CLIP]).astype(np.float32))
        if self.indicator is not None:
            parts.append(np.tile(self.indicator, (m, 1)))
        obs = np.concatenate(parts, 1)
        min_sep = d.min(-1).ravel() if n > 1 else np.full(m * n, np.inf)
        hit = (d <= c.collision_radius).any(-1).ravel()
        if terminated is None:  # a step: collisions, the penalty and the episode ends
            fresh = hit & ~res.terminated
            reward[fresh] += F.terminal_penalty(reward[fresh], self.params.coef)
            terminated = res.terminated | hit
            ended = terminated.reshape(m, n).any(-1)
            limit = self.spec.truncated(self.steps)
            ended_rows = np.repeat(ended, n)
            truncated = np.where(ended_rows, ~terminated, np.repeat(limit, n))
            ended = ended | limit
        return MultiStep(res, obs, reward, terminated, truncated, ended, sep, min_sep, avoid,
                         hit, hit.reshape(m, n).any(-1))

    def _avoidance(self, res, true, seen, obs):
        """(the velocity term's change (m n,), the observed v_a (m n, 3)): on the rows with
        v_a != 0, the single env's velocity term ``-w_vel |v - v_c| / s_vel`` becomes
        ``-w_vel |v - v_c - v_a| / s_vel``, and so do the observed guidance errors in ``obs``
        (coarse and fine, written in place; with ``observation.guidance_features``): the
        policy observes the error the reward prices. The other rows keep the core's values
        bit for bit. ``true`` and ``seen``: (states (m, n, 26), distances) of the true and
        the observed states (the same objects with ideal sensors): the reward's field is the
        true states', the observed one the observed states'."""
        c, coef = self.coupling, self.params.coef
        (x, d), (xo, do) = true, seen
        va = F.avoidance_velocity(x[..., L.P], d, c.avoidance_radius,
                                  c.avoidance_speed).reshape(-1, 3)
        vo = va if xo is x else F.avoidance_velocity(xo[..., L.P], do, c.avoidance_radius,
                                                    c.avoidance_speed).reshape(-1, 3)
        on = (va != 0.0).any(-1)
        change = np.zeros(len(va))
        target = res.state.target[:, :3]
        if on.any():
            g = F.guidance_error(x.reshape(-1, L.STATE_SIZE)[on], target[on], coef) - va[on]
            term = -coef[core.K.W_VEL] * np.sqrt((g * g).sum(-1)) / coef[core.K.S_VEL]
            change[on] = term - res.terms[on, core.TERM_NAMES.index("velocity")]
        on_seen = on if vo is va else (vo != 0.0).any(-1)
        if on_seen.any() and self.spec.config.observation.guidance_features:
            g = g if vo is va else (F.guidance_error(xo.reshape(-1, L.STATE_SIZE)[on_seen],
                                                     target[on_seen], coef) - vo[on_seen])
            clip = coef[core.K.O_CLIP]
            obs[on_seen, _V_GUIDE] = np.clip(g / coef[core.K.O_VEL], -clip, clip)
            obs[on_seen, _V_GUIDE_FINE] = np.tanh(g / coef[core.K.F_VEL])
        return change, vo

    def infos(self, out: MultiStep) -> list[dict]:
        """One info dict per row: the single env's keys plus ``reward_separation``,
        ``reward_avoidance``, ``min_separation`` [m], ``follower_collision`` and
        ``formation_success`` (every follower of the row's formation has ``is_success`` and
        none collided)."""
        infos = self.spec.infos(out.res)
        n = self.n
        collided = np.repeat(out.collided, n).tolist()
        whole = out.res.is_success.reshape(-1, n).all(-1) & ~out.collided
        formation_success = np.repeat(whole, n).tolist()
        for i, info in enumerate(infos):
            info["reward_separation"] = float(out.separation[i])
            info["min_separation"] = float(out.min_separation[i])
            info["reward_avoidance"] = float(out.avoidance[i])
            info["follower_collision"] = collided[i]
            info["formation_success"] = formation_success[i]
            if out.hit[i]:
                info["termination"] = "+".join(filter(None, (info["termination"],
                                                             FOLLOWER_COLLISION)))
        return infos


def make_batch(m: int = 1, scenario="default", formation="triangle", n_followers=None,
               neighbours=None, collision_radius=2.0, separation_radius=10.0,
               separation_weight=1.0, neighbour_scale=10.0, agent_indicator=False,
               avoidance_speed=0.0, avoidance_radius=20.0,
               max_episode_steps=TASK_LIMIT, **overrides) -> MultiBatch:
    """A :class:`MultiBatch` of m formations from :func:`formation_env.multi.parallel_env`'s
    arguments, each checked (ValueError / TypeError naming it and its allowed range)."""
    config = make_config(scenario, **overrides)
    if config.task.randomize_target:
        raise ValueError("task.randomize_target must be False: the formation sets the targets")
    geom = F.make_geometry(formation, n_followers)
    n = geom.n
    k = min(2, n - 1) if neighbours is None else neighbours
    if not validation.is_int(k) or not 0 <= k <= n - 1:
        raise ValueError(f"neighbours must be an int in [0, n_followers - 1 = {n - 1}], "
                         f"got {validation.short(k)}")
    coupling = Coupling(
        int(k), _positive(collision_radius, "collision_radius", "m"),
        _positive(separation_radius, "separation_radius", "m"),
        _positive(separation_weight, "separation_weight", "", zero=True),
        _positive(neighbour_scale, "neighbour_scale", "m"),
        _flag(agent_indicator, "agent_indicator"),
        _positive(avoidance_speed, "avoidance_speed", "m/s", zero=True),
        _positive(avoidance_radius, "avoidance_radius", "m"))
    F.check_separated(geom.start, coupling.collision_radius, "formation start")
    F.check_separated(geom.target, coupling.collision_radius, "formation target")
    if coupling.avoidance_speed > 0.0:  # else the field would hold them off their targets
        F.check_separated(geom.target, coupling.avoidance_radius, "formation target",
                          "avoidance_radius")
    return MultiBatch(AdapterSpec(config, max_episode_steps), geom, coupling, m)


def _flag(value, name) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be True or False, got {type(value).__name__} "
                        f"{validation.short(value)}")
    return bool(value)


def _positive(value, name, unit, zero=False) -> float:
    ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)
    if not ok or not np.isfinite(value) or value < 0 or (value == 0 and not zero):
        bound = ">= 0" if zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}{' ' + unit if unit else ''}, "
                         f"got {validation.short(value)}")
    return float(value)
