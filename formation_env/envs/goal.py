"""FormationGoal6DOF-v0: the goal-conditioned env (Gymnasium-Robotics convention) over the same
core as Formation6DOF-v0, for hindsight experience replay (HER).

:class:`GoalSpec` holds what the single env (:class:`FormationGoal6DOFEnv`) and the vector env
(:class:`FormationGoal6DOFVectorEnv`) share: the ``Dict`` observation, the goal layout, the
reward inputs that go into ``info`` and the vectorised ``compute_reward`` /
``compute_terminated`` / ``compute_truncated``. Both adapters are the Formation6DOF-v0 adapters
with the configuration's randomised target (``task.target_distribution = "shell"`` by default)
and their output re-arranged: the physics, the target draws, the reward, the termination and
the success test are the core's (:mod:`formation_env.core`), never recomputed here.

The goal is the relative pose: ``g = [p (3) m, LVLH; q (4) follower body relative to leader
body, scalar first, eta >= 0]``. ``compute_reward(achieved_goal, desired_goal, info)`` rebuilds
the transition from ``info["reward_inputs"]`` (:data:`REWARD_INPUTS`: the state after the step,
the position before it, the action and the step count) with the achieved pose in place of the
state's and the desired pose as the target, and evaluates it with :func:`core.reward`: the
core's step reward for that goal, bit for bit. An ``info`` without them (SB3's
``HerReplayBuffer`` with its default ``copy_info_dict=False`` passes empty dicts) has them
looked up by the achieved goal in :data:`TRANSITIONS`, the process's memory of its goal envs'
recent steps. Every goal and reward input is checked first (one-line ValueErrors).

This module holds the env classes (the registered entry points) and the :class:`GoalMethods`
wrapper; :class:`GoalSpec`, the layouts, the checks and :data:`TRANSITIONS` are
:mod:`formation_env.envs.goal_spec`'s, re-exported here.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from formation_env import core
from formation_env.config import EnvConfig
from formation_env.dynamics import layout as L
from formation_env.envs.formation import Formation6DOFEnv
from formation_env.envs.goal_spec import (  # noqa: F401  (re-exported)
    GOAL_SIZE,
    GOAL_TASK,
    OBSERVATION_FEATURES,
    REWARD_INPUTS,
    REWARD_INPUTS_SIZE,
    RI_ACTION,
    RI_NONFINITE,
    RI_P_BEFORE,
    RI_STATE,
    RI_T,
    TRANSITION_MEMORY_SIZE,
    TRANSITIONS,
    GoalSpec,
    TransitionMemory,
    canonical_quaternions,
    goal_config,
)
from formation_env.envs.spec import TASK_LIMIT
from formation_env.envs.vector import Formation6DOFVectorEnv


class GoalMethods(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A wrapper that gives the env beneath it ``compute_reward`` / ``compute_terminated`` /
    ``compute_truncated`` (the wrapped env's, found with ``env.get_wrapper_attr``): Gymnasium
    1.x wrappers forward no attributes. ``gym.make("FormationGoal6DOF-v0")`` needs none (it
    returns the env itself); wrap an env that has wrappers around it, e.g.
    ``GoalMethods(gym.make("FormationGoal6DOF-v0", max_episode_steps=100))``, for code that
    calls ``env.compute_reward`` (SB3's ``check_env``). Steps and resets pass through."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_reward")(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_terminated")(achieved_goal, desired_goal,
                                                               info)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self.env.get_wrapper_attr("compute_truncated")(achieved_goal, desired_goal, info)


class _GoalMethods:
    """The goal-env methods of Gymnasium-Robotics' convention, for any batch of goals and the
    infos of :class:`GoalSpec` (shared by the single and the vector goal env)."""

    goal_spec: GoalSpec

    def compute_reward(self, achieved_goal, desired_goal, info):
        return self.goal_spec.compute_reward(achieved_goal, desired_goal, info)

    def compute_terminated(self, achieved_goal, desired_goal, info):
        return self.goal_spec.compute_terminated(achieved_goal, desired_goal, info)

    def compute_truncated(self, achieved_goal, desired_goal, info):
        return self.goal_spec.compute_truncated(achieved_goal, desired_goal, info)


class FormationGoal6DOFEnv(_GoalMethods, Formation6DOFEnv):
    r"""Spacecraft formation flying, full 6-DOF, goal-conditioned: fly the follower to a pose
    drawn each episode (Gymnasium-Robotics' goal-env convention, for HER).

    ## Description
    The physics, actuators, start, reward, termination and success test of
    ``Formation6DOF-v0`` (its docstring is the full spec), with two differences: the desired
    pose is drawn each episode (by default a position uniform in the volume of the 20-200 m
    shell around the leader, outside the 2 m keep-out radius, and an attitude uniform on
    SO(3)), and the observation is a ``Dict`` that separates the goal from the rest, so that
    hindsight experience replay can relabel the goal of stored transitions and recompute their
    reward with :meth:`compute_reward`.

    ## Action Space
    As ``Formation6DOF-v0``: ``Box(-1, 1, (6,), float32)``, force (LVLH) and torque (body) in
    units of the actuator limits, the same map and the same errors for bad actions.

    ## Observation Space
    ``Dict`` with three keys:

    | Key               | Space               | Content                                  |
    |-------------------|---------------------|------------------------------------------|
    | ``observation``   | ``Box (14,) float32``| v / 0.3 m/s, w_r / 0.1 rad/s (clipped to |
    |                   |                     | +-10), cos nu, sin nu, tanh(v / 0.03 m/s),|
    |                   |                     | tanh(w_r / 0.003 rad/s); +2 with         |
    |                   |                     | ``observation.time_to_go``               |
    | ``achieved_goal`` | ``Box (7,) float64``| the pose: p [m] (LVLH), q_r (eta >= 0)   |
    | ``desired_goal``  | ``Box (7,) float64``| the target: p_d [m], q_d (eta >= 0)      |

    ``observation`` holds only the goal-free features of ``Formation6DOF-v0``'s observation
    (the columns of the same compiled pass): a position or attitude error in it would be wrong
    for a relabelled goal. A policy builds the errors from the two goals (the training recipe's
    ``agents.goal.GoalFeaturesExtractor`` computes exactly the default env's error features, in
    the network). ``observation.guidance_features`` has no effect here (they depend on the goal).

    ## Rewards
    ``Formation6DOF-v0``'s reward for the episode's goal, every term in ``info["reward_*"]``.
    ``compute_reward(achieved_goal, desired_goal, info)`` is that reward for any goals: it
    rebuilds the transition from ``info["reward_inputs"]`` (37,) -- the state after the step,
    the position before it (the optional progress term), the action (the effort and fuel terms),
    the step count (the optional arrival time) and whether the step went non-finite -- puts the
    achieved pose into the state and the desired pose into the target, and evaluates it with
    the core's reward (:func:`formation_env.core.reward`). The velocity and rate guidance terms
    read v and w_r from that state and the guidance field from the desired goal, so a relabelled
    reward is exactly the reward the env pays for that goal: equal, bit for bit, for any batch
    shape. ``info`` may be one info (broadcast over the goals), a sequence or array of infos
    (SB3's ``HerReplayBuffer`` passes an array of dicts) or a batched info (the vector env's).

    Stock SB3 HER works as its docs show it, ``SAC("MultiInputPolicy",
    gym.make("FormationGoal6DOF-v0"), replay_buffer_class=HerReplayBuffer)``: with the default
    ``copy_info_dict=False`` SB3 keeps no infos and calls ``compute_reward(next achieved goals,
    goals, [{}, ...])``. An ``info`` without ``reward_inputs`` (None, ``{}`` or empty dicts) has
    them looked up by the achieved goal (its exact float64 bits, as the env returned it) in
    :data:`TRANSITIONS`: every goal env of the process (single or vector; the envs of a
    ``DummyVecEnv`` or of the project's batched SB3 vec env) records the reward inputs of its
    last 1,000,000 steps (``TRANSITIONS.resize(n)``; about 450 bytes a step), so the reward is
    the same, bit for bit. That needs the steps to have run in the process of the env whose
    ``compute_reward`` is called (HER calls env 0's): with a ``SubprocVecEnv`` of several envs,
    a replay buffer loaded from disk or one larger than the memory, use
    ``replay_buffer_kwargs={"copy_info_dict": True}`` or ``agents.goal.FormationHerReplayBuffer``
    (the recipe's: 37 floats a transition), else ``compute_reward`` raises a ValueError saying
    so. ``gym.make`` returns the env itself (no ``PassiveEnvChecker`` / ``OrderEnforcing``:
    Gymnasium 1.x wrappers forward no attributes), so ``env.compute_reward`` and SB3's
    ``check_env(gym.make("FormationGoal6DOF-v0"))`` work; an env with wrappers around it can be
    wrapped in :class:`GoalMethods`, or use ``env.unwrapped.compute_reward`` /
    ``env.get_wrapper_attr("compute_reward")`` (what SB3's ``env_method`` does).

    The goal methods check their inputs first and raise a one-line ValueError naming the
    argument: a goal must be a real array of shape (..., 7), finite, with the position of norm
    <= 1e12 m and a unit quaternion (| |q| - 1 | <= 1e-6); ``info["reward_inputs"]`` of shape
    (..., 37), finite, with a valid state (:func:`formation_env.core.check_state`, with the
    achieved pose in it), an integer step count >= -1 and a 0/1 non-finite flag.

    The reward is Markov in (state after the step, goal, action): it does not read the hold
    counter. The success test does (see Episode End), so it stays a metric and is never a
    reward input: relabelling never needs the counter, and no term pays for reaching.

    ## Starting State
    As ``Formation6DOF-v0`` (10 m behind the leader, co-moving, with noise; true anomaly
    uniform). The target (``task.randomize_target``, on here) is drawn after the start from
    ``task.target_distribution``: ``"shell"`` (default here): position uniform in the volume
    of the shell of radii ``task.target_radius_range`` = (20, 200) m around the leader,
    attitude uniform on SO(3); ``"box"``: ``Formation6DOF-v0``'s randomised target.

    ## Episode End
    As ``Formation6DOF-v0``: terminated on collision (2 m), escape (1 km from the target),
    tumbling (1 rad/s) or a non-finite state; truncated at ``task.max_episode_steps`` (2000).
    ``compute_terminated`` / ``compute_truncated`` give both for any goals (escape is the only
    goal-dependent cause). ``info["is_success"]``: the default task's test -- within 1 m,
    1 cm/s, 1 deg and 0.1 deg/s of the desired goal, held over the last 300 s
    (``task.success_hold_time``); read it at the episode's end. It is not a termination: the
    episode runs on (the hold is part of the task). SB3's ``HerReplayBuffer`` keeps the
    recorded ``dones``: a relabelled goal more than 1 km from the achieved pose (the escape
    radius) would end the episode under that goal but is stored as not ended.

    ## Arguments
    ``gym.make("FormationGoal6DOF-v0", scenario="default", render_mode=None, **overrides)``:
    the arguments of ``Formation6DOF-v0``; ``task`` overrides are laid over
    ``{"randomize_target": True, "target_distribution": "shell"}``, e.g.
    ``task={"target_radius_range": [50, 100]}``. ``reset(seed, options)`` as there
    (``options={"state": x0}``). ``env.unwrapped.plant`` has the episode's goal as its target
    (what a model-based controller flies to).

    ## Version History
    * v0: initial version (the core of Formation6DOF-v0 with the reward "v4"; shell target
      distribution; ``reward_inputs`` in ``info``).
    * v0, later revision (same ID; observations, rewards and episodes unchanged bit for bit):
      ``gym.make`` returns the env without Gymnasium's ``PassiveEnvChecker`` and
      ``OrderEnforcing`` wrappers (``env.compute_reward`` works on it; the env checks the
      reset-before-step order itself); ``compute_reward`` / ``compute_terminated`` /
      ``compute_truncated`` take infos without ``reward_inputs`` (SB3's stock
      ``HerReplayBuffer``) through :data:`TRANSITIONS`, and refuse malformed goals and reward
      inputs with a one-line ValueError (a zero or huge goal and zero reward inputs raised
      ZeroDivisionError; NaN goals gave NaN rewards and ``compute_terminated`` True).
    """

    def __init__(self, scenario: str | EnvConfig | dict = "default",
                 render_mode: str | None = None, **overrides):
        super().__init__(goal_config(scenario, **overrides), render_mode)
        self.goal_spec = GoalSpec(self.adapter_spec)
        self.observation_space = self.goal_spec.observation_space

    def _goal_obs(self, obs):
        st = self._state
        out = self.goal_spec.observation(obs[None, :], st.x, st.target)
        return {k: v[0] for k, v in out.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        info["reward_inputs"] = GoalSpec.reset_inputs(self._state.x)[0]
        return self._goal_obs(obs), info

    def step(self, action):
        st = self._state
        if st is not None:
            p_before, t0 = st.x[0, L.P].copy(), self._steps
        obs, reward, terminated, truncated, info = super().step(action)
        a = np.asarray(action, dtype=np.float64).reshape(1, 6)
        info["reward_inputs"] = GoalSpec.reward_inputs(
            self._state.x, p_before, a, t0, "nonfinite" in info["termination"])[0]
        goal_obs = self._goal_obs(obs)
        TRANSITIONS.record(goal_obs["achieved_goal"][None, :], info["reward_inputs"][None, :])
        return goal_obs, reward, terminated, truncated, info

class FormationGoal6DOFVectorEnv(_GoalMethods, Formation6DOFVectorEnv):
    """``num_envs`` copies of :class:`FormationGoal6DOFEnv` (whose docstring is the spec)
    stepped together over the batched core: the registered ``vector_entry_point``
    (``gym.make_vec("FormationGoal6DOF-v0", n, vectorization_mode="vector_entry_point")``).

    Env i reset with ``seed`` gets ``seed + i`` and produces what the single env reset with
    ``seed + i`` produces; the arguments, auto-reset modes and errors are those of
    :class:`~formation_env.envs.vector.Formation6DOFVectorEnv`. Infos are batched
    (``info["reward_inputs"]`` (num_envs, 37)); ``compute_reward`` and the other goal methods
    take them as they are, or any of the forms the single env takes.
    """

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | str | None = TASK_LIMIT,
        render_mode: str | None = None,
        autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
        scenario: str | EnvConfig | dict = "default",
        **overrides,
    ):
        super().__init__(num_envs, max_episode_steps, render_mode, autoreset_mode,
                         scenario=goal_config(scenario, **overrides))
        self.goal_spec = GoalSpec(self.adapter_spec)
        self.single_observation_space = self.goal_spec.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def _goal_obs(self, obs):
        st = self._batch.state
        return self.goal_spec.observation(obs, st.x, st.target)

    @staticmethod
    def _add_inputs(info, transition, p_before, action, t0):
        """Put ``reward_inputs`` into the batched ``info`` (rows ``transition`` a step, the
        others a reset)."""
        x = info["state"]
        nonfinite = np.array(["nonfinite" in (s or "") for s in info["termination"]])
        tr = transition[:, None]
        ri = GoalSpec.reward_inputs(
            x, np.where(tr, p_before, x[:, L.P]), np.where(tr, action, 0.0),
            np.where(transition, t0, -1), nonfinite & transition)
        info["reward_inputs"], info["_reward_inputs"] = ri, info["_state"].copy()

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self._add_inputs(info, np.zeros(self.num_envs, dtype=np.bool_), 0.0, 0.0, 0)
        return self._goal_obs(obs), info

    def step(self, actions):
        b = self._batch
        n = self.num_envs
        if b.state is not None:
            p_before, t0 = b.state.x[:, L.P].copy(), b.steps.copy()
            skip = self._prev_done.copy()
        obs, reward, terminated, truncated, info = super().step(actions)
        a = core.check_action(actions, n)
        mode = self.autoreset_mode
        goal_obs = self._goal_obs(obs)
        if mode == AutoresetMode.NEXT_STEP:
            stepped = ~skip
            self._add_inputs(info, stepped, p_before, a, t0)
        elif mode == AutoresetMode.SAME_STEP:
            done = info.get("_final_info", np.zeros(n, dtype=np.bool_))
            stepped = ~done
            self._add_inputs(info, ~done, p_before, a, t0)
            if done.any():
                self._add_inputs(info["final_info"], done, p_before, a, t0)
                final_obs = info["final_obs"]
                fin = info["final_info"]
                for i in np.flatnonzero(done):
                    one = self.goal_spec.observation(final_obs[i][None, :], fin["state"][i:i + 1],
                                                     fin["target"][i:i + 1])
                    final_obs[i] = {k: v[0] for k, v in one.items()}
                    TRANSITIONS.record(one["achieved_goal"], fin["reward_inputs"][i:i + 1])
        else:
            stepped = np.ones(n, dtype=np.bool_)
            self._add_inputs(info, stepped, p_before, a, t0)
        TRANSITIONS.record(goal_obs["achieved_goal"][stepped], info["reward_inputs"][stepped])
        return goal_obs, reward, terminated, truncated, info
