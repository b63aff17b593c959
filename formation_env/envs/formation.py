"""Formation6DOF-v0: the single-env Gymnasium adapter over :mod:`formation_env.core`."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.envs.registration import EnvSpec

from formation_env import core, pipeline
from formation_env.config import EnvConfig, make_config
from formation_env.dynamics import layout as L
from formation_env.envs.spec import TERM_KEYS, AdapterSpec, Plant

#: Action dtypes that need no conversion beyond a float64 copy (the common, fast case).
_FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


class Formation6DOFEnv(gym.Env):
    r"""Leader-follower spacecraft formation flying, full 6-DOF: fly the follower to a pose.

    ## Description
    Two spacecraft fly in formation on an eccentric Earth orbit. The *leader* follows its orbit
    (perturbed by J2 and drag in the default ``free`` mode) with its body held on its LVLH frame
    (x radial, y along-track, z orbit normal). The agent commands the *follower*'s force and
    torque: it must bring the follower from 10 m behind the leader to the desired relative
    pose -- position p_d = [100, 70, 50] m in LVLH and relative attitude q_d = [0, 1, 0, 0]
    (180 deg about x) -- and hold it, against the time-varying relative dynamics of an e = 0.2
    orbit and the perturbations. The physics is the nonlinear Euler-Lagrange model of
    :mod:`formation_env.dynamics` (derived, with its corrections to the seed paper, in
    docs/model.md), integrated with RK4 (``substeps`` per control step) under a zero-order-hold
    input.

    ## Action Space
    ``Box(-1, 1, (6,), float32)``, mapped inside to ``limit * sign(a) |a|^k`` (the actuator
    limits; k = ``actuators.action_exponent``, default 1: linear, 3: cubic, fine near zero).
    Finite actions outside [-1, 1] are clipped first (documented, not an error). Any real
    numeric (bool, int or float) array-like of shape (6,) is accepted, a CPU torch tensor
    without grad too; anything else raises ``ValueError`` naming what is wrong: NaN or infinite
    entries (their indices), a wrong shape, complex values (not truncated), strings or objects
    (not parsed), a torch tensor that requires grad or lives on a GPU (pass
    ``action.detach().cpu().numpy()``).

    | Num | Action                               | Unit at 1.0 (default)   |
    |-----|--------------------------------------|-------------------------|
    | 0-2 | follower force F_x, F_y, F_z         | ``max_force`` = 0.5 N   |
    | 3-5 | follower torque tau_x, tau_y, tau_z  | ``max_torque`` = 1e-4 N m |

    The force is in the leader's LVLH axes (``actuators.force_frame = "lvlh"``) or the
    follower's body axes (``"body"``); the torque is in the follower's body axes.

    Imperfect actuators (off by default; on in ``scenario="realistic"``, models in
    :mod:`formation_env.realism`): ``actuators.pulse_width`` rounds each force axis's on-time
    ``|a_F| dt`` to whole pulses (minimum impulse bit ``max_force * pulse_width``; the reward's
    effort term and the delta-v count the rounded command), ``thrust_error_pct`` and
    ``misalignment_deg`` scale and rotate the delivered force (drawn per episode),
    ``torque_noise`` adds a white torque noise [N m].

    ## Observation Space
    ``Box(low, high, (27,), float32)``; 7 more with ``task.randomize_target``, 12 more with
    ``observation.guidance_features`` (the shipped training recipes turn them on), 2 more with
    ``observation.time_to_go``. Notation:
    e_p = p - p_d [m] (LVLH), v = p_dot [m/s] (rate of the LVLH components), q_e = conj(q_d)
    (x) q_r (follower body relative to the desired body, scalar part made >= 0), phi its rotation
    vector [rad], w_r the relative angular velocity [rad/s] (follower body axes), nu the leader's
    true anomaly. Coarse features are clipped to +-``observation.clip`` (10).

    | Num   | Observation                        | Scaling (defaults)        | Bound |
    |-------|------------------------------------|---------------------------|-------|
    | 0-2   | position error e_p                 | e_p / 100 m               | 10    |
    | 3-5   | relative velocity v                | v / 0.3 m/s               | 10    |
    | 6-9   | error quaternion q_e (eta >= 0)    | unit                      | 1     |
    | 10-12 | relative angular velocity w_r      | w_r / 0.1 rad/s           | 10    |
    | 13-14 | orbital phase cos nu, sin nu       | unit                      | 1     |
    | 15-17 | fine position                      | tanh(e_p / 3 m)           | 1     |
    | 18-20 | fine velocity                      | tanh(v / 0.03 m/s)        | 1     |
    | 21-23 | fine attitude                      | tanh(phi / 0.05 rad)      | 1     |
    | 24-26 | fine rate                          | tanh(w_r / 0.003 rad/s)   | 1     |
    | 27-29 | target position (randomised only)  | p_d / 100 m               | 10    |
    | 30-33 | target attitude (randomised only)  | q_d, eta >= 0             | 1     |
    | 34-36 | velocity guidance error (*)        | (v - v_c) / 0.3 m/s       | 10    |
    | 37-39 | rate guidance error (*)            | (w_r - w_c) / 0.1 rad/s   | 10    |
    | 40-42 | fine velocity guidance error (*)   | tanh((v - v_c) / 0.03 m/s)| 1     |
    | 43-45 | fine rate guidance error (*)       | tanh((w_r - w_c) / 0.003) | 1     |
    | 46-47 | time to go (**)                    | (T - t) / T, (t_a - t) / T| 1     |

    (*) With ``observation.guidance_features`` only; at 27-38 when the target is not
    randomised. v_c and w_c are the guidance field of the reward (see Rewards): these are the
    errors its velocity and rate terms price, which a policy otherwise has to reconstruct from
    e_p, v, phi and w_r through the saturation.

    (**) With ``observation.time_to_go`` only, after the optional groups present (at 27-28
    alone, 39-40 with the guidance errors): the time left to the time limit
    T = ``task.max_episode_steps`` dt and to the arrival time t_a = ``task.arrival_time``,
    over T (t the time since the reset; the second is negative after the arrival). The fuel
    scenario turns them on: its reward depends on the time.

    With ``scenario.navigation`` (the ``realistic`` scenario) the observation is computed from
    the *measured* relative state -- p, v, q_r and w_r with a per-episode bias and white noise,
    optionally one step old -- instead of the true one (the leader's orbit is known); see
    :mod:`formation_env.realism`. The reward, the termination, the success and
    ``info["state"]`` stay the true state's.

    The attitude enters only through q_e, so the observation (and the reward) are the same for
    q_r and -q_r. With ``force_frame = "body"`` and a leader not held on LVLH the policy does
    not observe the leader's attitude in LVLH.

    ## Rewards
    Dense, per step, on the state after the step. **It builds a guidance law into the reward**
    (reward version "v4": linear position, attitude, velocity and rate terms, two-scale
    exponential position and attitude kernels, an effort term and a terminal penalty that makes
    ending never pay, as tabulated below): the velocity and rate terms reward matching a
    guidance field, the commanded velocity v_c = -sat(0.04 e_p, 0.3 m/s) and rate
    w_c = -sat(0.08 phi, 0.03 rad/s) (sat limits the norm). This is strong prior knowledge; say
    so when reporting results. theta = 2 acos(|eta_e|) is the attitude error, a_F and a_T the
    force and torque parts of the applied command in units of the limits (after the map).
    Weights (``reward.*``, defaults):

    | Term (``info`` key)       | Formula                                             |
    |---------------------------|-----------------------------------------------------|
    | ``reward_position``       | -0.1 abs(e_p) / 100 m                               |
    | ``reward_attitude``       | -0.1 theta / pi                                     |
    | ``reward_velocity``       | -1.0 abs(v - v_c) / 0.3 m/s  (linear, uncapped)     |
    | ``reward_rate``           | -1.0 abs(w_r - w_c) / 0.03 rad/s  (linear, uncapped)|
    | ``reward_position_fine``  | 0.5 exp(-abs(e_p) / 1 m) + 0.5 exp(-abs(e_p) / 0.1 m)|
    | ``reward_attitude_fine``  | 0.5 exp(-theta / 1 deg) + 0.5 exp(-theta / 0.1 deg) |
    | ``reward_ctrl``           | -(0.05 abs(a_F) + 0.01 abs(a_T))  (fuel and effort) |
    | ``reward_terminal``       | on termination: (min(r, 0) - r_max) / (1 - 0.99)    |

    Optional parts, off by default (the ``fuel`` scenario turns them on): ``reward.fuel_weight``
    w_dv adds -w_dv abs(F) dt / m_f (the delta-v increment, per m/s) to ``reward_ctrl``;
    ``reward.progress_weight`` w_pr adds w_pr (abs(e_p) before the step - abs(e_p) after it)
    to ``reward_position`` (it sums to w_pr (abs(e_p(0)) - abs(e_p(end))) whatever the path);
    with ``task.arrival_time`` t_a > 0 the position terms (the linear part of
    ``reward_position`` and ``reward_position_fine``) are zero before t_a; ``reward.hold_bonus``
    b adds b to ``reward_position_fine`` at each step from t_a on that is inside every success
    tolerance (and b to r_max).

    The linear terms are unbounded below, by design (a capped term gives no gradient once an
    error passes the cap). Inside the task's bounds they are small: the escape radius and the
    tumbling limit end an episode first. A step that leaves them by far, on extreme but valid
    settings, pays in proportion: a 1 kg, 1000 m^2 follower on a 100 km circular orbit
    escapes in its first step at -1.9e6 (measured). Train such settings with reward
    normalisation (the recipes' ``normalize``) or a clipping wrapper
    (``gymnasium.wrappers.ClipReward``).

    r is the sum of the other terms and r_max = 2 the largest per-step reward, so ending an
    episode is always worse than staying at the terminal state's reward forever (and by the
    discounted value of the best reward): ending never pays. The start is worth about -2 per
    step, a held target about +2. Every term is in ``info`` from ``reset`` too (with zero
    action and no terminal term).

    ## Starting State
    The seed's start: the follower 10 m behind the leader along-track with the leader's
    inertial velocity (``co_moving_velocity``) and attitude (q_r = identity, w_r = 0), plus
    uniform noise per axis: position +-1 m, velocity +-0.01 m/s, attitude a rotation vector
    +-5 deg, rate +-0.3 deg/s (``task.start_*``). The leader starts at a true anomaly drawn
    uniformly in [0, 360) deg (``orbit.true_anomaly_deg``) on the seed's orbit: perigee radius
    6621 km, e = 0.2, i = 10 deg, RAAN = argument of perigee = 0. With
    ``task.randomize_target`` the target is p_d + uniform +-50 m per axis and q_d times a rotation
    of uniform angle in [0, 180] deg about a random axis (``task.target_distribution = "box"``,
    the default); with ``"shell"`` a position uniform in the volume of the shell
    ``task.target_radius_range`` around the leader and an attitude uniform on SO(3) (the
    goal-conditioned ``FormationGoal6DOF-v0``'s default).

    With ``scenario.dispersion`` the follower's true mass, inertia, centre of pressure and drag
    coefficient are drawn at each reset around the nominal ``follower`` values (the dynamics
    use them; ``plant`` keeps the nominal model), and with ``scenario.navigation`` a navigation
    bias is drawn; these draws (and the per-step noises) come from a generator spawned from the
    env's own seed sequence, so the start state of a seed is the default env's.

    ## Episode End
    Terminated (a physical outcome): collision (within ``keep_out_radius`` = 2 m of the
    leader), escape (farther than ``escape_radius`` = 1 km from the target), tumbling
    (abs(w_r) > ``max_rate`` = 1 rad/s) or a non-finite state (the last finite state is kept).
    ``info["termination"]`` names the cause. Truncated by the time limit: 2000 steps of 1 s
    (``task.max_episode_steps``; the env truncates itself, Gymnasium's ``TimeLimit`` is not
    needed). ``gym.make(..., max_episode_steps=N)`` still adds ``TimeLimit(N)`` on top, which
    can only shorten the episodes; lengthen them with ``task={"max_episode_steps": N}``.
    ``info["is_success"]``: position error <= 1 m, speed <= 1 cm/s, attitude error <= 1 deg and
    rate <= 0.1 deg/s, all held over the last 300 s (``task.success_*``); read it at the
    episode's end.

    Calling ``step()`` again after ``terminated = True`` without ``reset()`` is a caller error
    that Gymnasium leaves undefined; here it does what Gymnasium's classic-control envs
    (CartPole) do: it warns once per episode ("You are calling 'step()' even though this
    environment has already returned terminated = True ..."), the physics keeps going, and it
    returns reward 0.0 with every ``reward_*`` term 0.0 (the terminal penalty is paid once, on
    the terminating step), ``terminated = True``, ``info["is_success"] = False`` and
    ``info["termination"]`` the cause that ended the episode.

    ``info`` also carries the physical state ``info["state"]`` (26,) in SI units
    (:mod:`formation_env.dynamics.layout`), ``position_error`` [m], ``velocity_error``
    (abs(v)) [m/s], ``attitude_error`` [deg], ``rate_error`` (abs(w_r)) [deg/s],
    ``distance_to_leader`` [m], ``delta_v`` used so far [m/s] (sum of abs(F) dt / m_f) and
    ``target`` (7,).

    ## Arguments
    ``gym.make("Formation6DOF-v0", scenario="default", render_mode=None, **overrides)``

    | Argument            | Default        | Meaning                                        |
    |---------------------|----------------|------------------------------------------------|
    | ``scenario``        | ``"default"``  | name in configs/envs (default, seed, hard,     |
    |                     |                | fuel, realistic), a .yml path, a mapping or an |
    |                     |                | ``EnvConfig``                                  |
    | ``render_mode``     | ``None``       | ``"rgb_array"`` (frame) or ``"human"`` (window)|
    | ``orbit``           | seed orbit     | mapping merged into ``OrbitConfig``            |
    | ``leader``          | seed craft     | mapping merged into ``Spacecraft``             |
    | ``follower``        | seed craft     | (100 kg, J = diag(0.06, 0.06, 0.003) kg m^2,   |
    |                     |                | drag area 1 m^2, C_d 2.2)                      |
    | ``perturbations``   | J2, drag, GG   | mapping merged into ``Perturbations``          |
    | ``actuators``       | 0.5 N, 1e-4 N m| mapping merged into ``ActuatorConfig`` (also   |
    |                     |                | ``force_frame``: ``"lvlh"`` or ``"body"``, and |
    |                     |                | the error models, off by default)              |
    | ``navigation``      | perfect        | mapping merged into ``NavigationConfig``       |
    | ``dispersion``      | none           | mapping merged into ``DispersionConfig``       |
    | ``leader_mode``     | ``"free"``     | ``"free"`` or ``"controlled"`` (the seed's)    |
    | ``leader_attitude`` | ``"lvlh"``     | ``"lvlh"``, ``"inertial"`` or ``"rigid"``      |
    | ``dt``              | 1.0 s          | control step (zero-order hold)                 |
    | ``substeps``        | 2              | RK4 substeps per control step                  |
    | ``task``            | see above      | mapping merged into ``TaskConfig``             |
    | ``reward``          | see Rewards    | mapping merged into ``RewardConfig``           |
    | ``observation``     | see the table  | mapping merged into ``ObservationConfig``      |

    Example: ``gym.make("Formation6DOF-v0", scenario="hard", task={"randomize_target": True})``.
    Every field, its unit and allowed range: :mod:`formation_env.config`. A bad value raises
    ``ValueError`` naming the field; an unknown scenario name lists the available ones.

    ``reset(seed=None, options=None)``: ``seed`` an int >= 0 or None; ``options`` None or a
    dict whose only allowed key is ``"state"``: ``reset(options={"state": x0})`` starts from a
    given physical state x0 (26,) (:mod:`formation_env.dynamics.layout`; the target is drawn as
    usual). x0 must be real and finite, with both quaternions (leader q_il [6:10], relative
    q_r [19:23]) unit to within 1e-6, the leader and the follower outside the Earth (at least
    R_E from its centre), the leader's velocity not parallel to its position, and
    positions <= 1e12 m, speeds <= 1e6 m/s, rates <= 1e4 rad/s (``core.check_state``).
    Anything else raises ``TypeError`` / ``ValueError`` naming the argument (e.g.
    ``options['state'][19:23] (relative quaternion q_r)``) and what is allowed, before the env
    changes.

    The public model interface is ``env.unwrapped.plant``
    (:class:`~formation_env.envs.spec.Plant`: configuration, physical state -- the measured one
    under ``scenario.navigation`` --, target, the *nominal* packed physics parameters, actuator
    limits and action map, ``dt``, time limit, batch-first with one row); the vector and SB3
    adapters have the same ``plant`` with one row per env. Other attributes: ``config``
    (EnvConfig), ``adapter_spec`` (:class:`~formation_env.envs.spec.AdapterSpec`: spaces, time
    limit, info layout, seeding rule), ``model_params`` (ModelParams), ``params`` (the packed
    parameter vector), ``state`` (26,), ``target_p`` (3,), ``target_q`` (4,), ``action_scale``
    (6,) the actuator limits (action 1), ``action_exponent`` (the action map
    ``u = action_scale * sign(a) |a|^k``), ``dt`` [s].

    ## Version History
    * v0: initial version (the seed paper's physics with its corrections, docs/model.md;
      reward "v4"). Revised since under the same ID, each revision leaving the default episodes
      bit for bit as they were (the full text of each: docs/environment.md, "Version history"):
      clear errors for bad input and a warning for a step after the end; the time limit owned by
      the env (``task.max_episode_steps``, no ``TimeLimit`` wrapper); options, all off by
      default: solar radiation pressure, J3, guidance-error features, the fuel-optimal task
      (``scenario="fuel"``), the realistic GNC scenario (``scenario="realistic"``), the
      ``"shell"`` target distribution and the goal-conditioned ``FormationGoal6DOF-v0``; the
      triangle-inequality warning, the keep-out check of a reset state and a bounded render
      history.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        scenario: str | EnvConfig | dict = "default",
        render_mode: str | None = None,
        **overrides,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.config: EnvConfig = make_config(scenario, **overrides)
        self.render_mode = render_mode
        self.adapter_spec = spec = AdapterSpec(self.config)
        self._p = spec.core_params
        vars(self).update(spec.model_attributes())
        self.observation_space = spec.observation_space
        self.action_space = spec.action_space
        self._limit = spec.max_episode_steps or math.inf  # the time limit [steps]
        self._steps = 0
        self._state: core.State | None = None
        self._p1 = self._p._replace(model=np.ascontiguousarray(self._p.model[None, :]))
        # the step (fused, the default; or through the navigation, actuator and dispersion
        # models): its outputs are reused, what the env hands out it copies
        self._pipeline = pipeline.make(self._p1, 1)
        self._history = None  # a render.RenderHistory while rendering
        self._renderer = None
        self._ended: str | None = None  # the termination cause once terminated, until reset
        self._warned_after_end = False

    # --- public state ----------------------------------------------------------------------
    def _need_reset(self):
        if self._state is None:
            raise RuntimeError("call reset() before using the environment's state")
        return self._state

    @property
    def plant(self) -> Plant:
        """The physical model and state, one row (:class:`~formation_env.envs.spec.Plant`; with
        ``scenario.navigation`` its state is the measured one)."""
        return self.adapter_spec.plant(self._pipeline.observed(self._need_reset()))

    @property
    def spec(self) -> EnvSpec | None:
        """Gymnasium's EnvSpec (set by ``gym.make``); its ``max_episode_steps`` is the env's own
        time limit when the registration gives none."""
        return self._env_spec

    @spec.setter
    def spec(self, value: EnvSpec | None):
        if value is not None and value.max_episode_steps is None:
            value = dataclasses.replace(value,
                                        max_episode_steps=self.adapter_spec.max_episode_steps)
        self._env_spec = value

    _env_spec: EnvSpec | None = None

    @property
    def state(self) -> np.ndarray:
        """The physical state (26,) in SI units (a copy)."""
        return self._need_reset().x[0].copy()

    @property
    def target_p(self) -> np.ndarray:
        """Desired relative position p_d (3,) [m], LVLH."""
        return self._need_reset().target[0, :3].copy()

    @property
    def target_q(self) -> np.ndarray:
        """Desired relative attitude q_d (4,), follower body relative to leader body."""
        return self._need_reset().target[0, 3:].copy()

    # --- Gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # every argument is checked before anything changes (or any compiled code runs)
        seed = core.check_seed(seed)
        options = core.check_options(options, ("state",))
        x0 = options.get("state")
        if x0 is not None:
            x0 = core.check_state(x0, self._p, "options['state']", single=True)
            self._check_outside_keep_out(x0)
        super().reset(seed=seed)
        st = core.initial(self.np_random, self._p, 1)
        if x0 is not None:
            st = core.from_physical(x0, self._p, st.target)
        self._pipeline.seed(0, self.np_random)
        res = self._pipeline.reset_rows([0], core.evaluate_initial(st, self._p1))
        self._state = res.state
        self._steps = 0
        self._ended = None
        self._warned_after_end = False
        if self.render_mode is not None:
            from formation_env.render import RenderHistory

            self._history = RenderHistory()  # bounded: a long episode stays small
            self._record(res)
        return res.observation[0], self._info(res)

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if type(action) is np.ndarray and action.shape == (6,) and action.dtype in _FLOAT_DTYPES:
            action = action.reshape(1, 6)  # valid as it is: skip the checks
        else:
            action = core.check_action(action, 1, single=True)
        res = self._pipeline.step(self._state, action)
        self._state = res.state
        self._steps += 1
        truncated = self._steps >= self._limit
        if self._steps > self._limit and not self._warned_after_end:
            self._warn_after_end("truncated")
        if self._history is not None:
            self._record(res)
        if self.render_mode == "human":
            self.render()
        info = self.adapter_spec.info_of_row(res)
        if self._ended is None:
            terminated = res.terminated.item()
            if terminated:
                self._ended = info["termination"]
            return res.observation[0].copy(), res.reward.item(), terminated, truncated, info
        # stepped past termination without reset: as Gymnasium's classic-control envs do
        if not self._warned_after_end:
            self._warn_after_end("terminated")
        for key in TERM_KEYS:
            info[key] = 0.0
        info["is_success"] = False
        info["termination"] = self._ended
        return res.observation[0].copy(), 0.0, True, truncated, info

    def _info(self, res: core.Step):
        return self.adapter_spec.info_of_row(res)

    def _check_outside_keep_out(self, x0: np.ndarray) -> None:
        """A start inside the keep-out sphere would be a collision at the first step."""
        keep_out = self.config.task.keep_out_radius
        distance = float(np.linalg.norm(x0[0, L.P]))
        if distance < keep_out:
            raise ValueError(
                f"options['state'][{L.P.start}:{L.P.stop}] (relative position p) must put the "
                f"follower outside the keep-out sphere (|p| >= task.keep_out_radius = "
                f"{keep_out:g} m), got |p| = {distance:.6g} m")

    def _warn_after_end(self, flag: str) -> None:
        """Warn once per episode of a step past its end (Gymnasium's classic-control text)."""
        gym.logger.warn(
            f"You are calling 'step()' even though this environment has already returned "
            f"{flag} = True. You should always call 'reset()' once you receive "
            f"'{flag} = True' -- any further steps are undefined behavior."
        )
        self._warned_after_end = True

    # --- rendering -------------------------------------------------------------------------
    def _record(self, res: core.Step):
        rec = res.record[0]
        self._history.append((res.state.x[0].copy(), res.state.target[0].copy(),
                              rec[core.R_POS_ERR], rec[core.R_ATT_ERR]))

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'Set it at creation, e.g. gym.make("Formation6DOF-v0", render_mode="rgb_array")'
            )
            return None
        if self._renderer is None:
            from formation_env.render import FormationRenderer

            self._renderer = FormationRenderer(self.config, human=self.render_mode == "human")
        frame = self._renderer.draw(self._history or [], self.dt)
        return frame if self.render_mode == "rgb_array" else None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        d = self.__dict__.copy()
        d["_renderer"] = None
        return d
