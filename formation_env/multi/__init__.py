"""FormationMulti6DOF: one leader, n followers (default 3) on the 6-DOF model, as a PettingZoo
``ParallelEnv`` (``pip install "formation-env[multi]"``).

:mod:`formation_env.multi.formation` (numpy only) holds the geometries and the coupling terms,
:mod:`formation_env.multi.batch` the stepping rules of m formations in one core batch,
:mod:`formation_env.multi.parallel` the PettingZoo env (imported by :func:`parallel_env`) and
:mod:`formation_env.multi.vec` an SB3 VecEnv with one row per follower (parameter-shared
training; no PettingZoo needed). The uncoordinated PD+ baseline: benchmarks/multi_pd.py.

PettingZoo's module convention: :func:`parallel_env` (the native ``ParallelEnv``),
:func:`env` (the AEC version: agents act one at a time, through PettingZoo's
``parallel_to_aec``) and :func:`raw_env` (the same AEC env; PettingZoo's name for the env
before its default wrappers -- ``parallel_to_aec`` already adds ``OrderEnforcingWrapper``, and
the env clips finite out-of-range actions itself). All three take the same keywords, with
``render_mode=None``, ``"rgb_array"`` or ``"human"`` (``metadata["render_modes"]``).

The agents of the env (:func:`parallel_env`'s, the AEC env's the same): ``follower_0 ..
follower_{n-1}``, each one row of one core batch; all share the leader. Per agent:

* action: ``Box(-1, 1, (6,))``, force and torque in units of the actuator limits, the
  single env's action map (Formation6DOF-v0's Action Space);
* observation: its Formation6DOF-v0 observation row (for its own target), then 6 features
  per each of its k nearest followers, nearest first: relative position / neighbour_scale and
  relative velocity / ``observation.velocity_scale``, clipped to +-``observation.clip``;
  with ``agent_indicator``, last (after v_a, below), the follower's index one-hot (n
  features, 1 at i): the standard way to let one shared policy give the followers
  different roles (without it the followers of a symmetric formation see the same
  situation and must agree on a handedness to pass each other);
* reward: its Formation6DOF-v0 reward (pose error, fuel, terminal term) plus the separation
  term ``-separation_weight * sum_j max(0, 1 - d_ij / separation_radius)`` (``info``
  ``reward_separation``); with ``avoidance_speed`` > 0, the velocity term prices the
  match to ``v_c + v_a`` instead of the single env's guidance command v_c, v_a a
  roundabout avoidance field (``speed * sum_j max(0, 1 - d_ij / avoidance_radius)
  (u_ij + x_hat x u_ij)``, u_ij the unit vector from follower j to i, x_hat the LVLH radial
  axis: apart, and turned to pass on the same side), ``info["reward_avoidance"]`` the
  change of the velocity term, and ``clip(v_a / observation.velocity_scale)`` (3 features)
  follows the neighbours' features in the observation;
* info: the single env's keys, plus ``reward_separation``, ``min_separation`` [m],
  ``follower_collision`` (True on the step two followers came within collision_radius) and
  ``formation_success`` (the formation's success: every follower's ``is_success`` and no
  follower collision; the same value for every agent; what train.py's evaluation and
  stopping rule read for this env).

Episode end (for all agents at once): two followers within ``collision_radius``, or any
follower's single-env termination (leader collision, escape, tumbling, non-finite). The
followers whose own state ended it are ``terminated`` (a follower collision pays the
single env's terminal penalty; ``info["termination"]`` names the cause, e.g.
``"follower_collision"``); the others are ``truncated``. Every agent is truncated at
``task.max_episode_steps``. Same seed, same trajectory.
"""

from __future__ import annotations

from formation_env.multi.formation import FORMATIONS, Geometry, make_geometry

__all__ = ["FORMATIONS", "Geometry", "env", "make_geometry", "parallel_env", "raw_env"]


def parallel_env(**kwargs):
    """The FormationMulti6DOF ``ParallelEnv``, as PettingZoo's own ``parallel_env()``.

    Its agents, their spaces, rewards and infos and the episode end: the module docstring.

    Args (keywords):
        render_mode: None (default), ``"rgb_array"`` (``render()`` returns a frame with one
            panel per follower) or ``"human"`` (that frame in a pyplot window, after every
            step) (:meth:`~formation_env.multi.parallel.FormationMultiEnv.render`).
        scenario: and every other keyword not listed here, as ``gym.make("Formation6DOF-v0",
            ...)`` (``task.randomize_target`` must stay False; ``task.start_position`` and
            ``target_*`` are replaced by the formation, the start noise is kept).
            ``scenario="realistic"`` (and any ``navigation``, ``actuators`` error or
            ``dispersion`` option) gives each follower its own navigation errors, actuator
            errors and dispersed parameters (:mod:`formation_env.realism`; its random numbers
            from generators spawned from the formation's, follower i's the i-th): what a
            follower observes (its core row, its neighbours' features, v_a and the guidance
            errors) comes from the measured states, its reward, the collisions and the episode
            end from the true ones; ``plant.state`` is the measured one. (Refused before
            the rows stepped through :mod:`formation_env.pipeline`.)
        formation: ``"triangle"`` (default), ``"tetrahedron"``, ``"crossing"`` (an n-gon that
            reconfigures to its mirror image: straight paths cross at the centre) or a mapping
            (:func:`formation_env.multi.formation.make_geometry`).
        n_followers: followers (default: the preset's, 3 or 4).
        neighbours: k, in [0, n - 1] (default min(2, n - 1)).
        collision_radius: [m] (2); separation_radius [m] (10); separation_weight (1);
        neighbour_scale: [m] (10).
        agent_indicator: append the one-hot follower index to the observation (False).
        avoidance_speed: [m/s] (0: off), avoidance_radius: [m] (20; the targets must lie
            farther apart, else the field would hold the followers off them).
    """
    try:
        from formation_env.multi.parallel import FormationMultiEnv
    except ImportError as e:  # pettingzoo missing
        raise ImportError(f"formation_env.multi.parallel_env needs PettingZoo: pip install "
                          f"'formation-env[multi]' ({e})") from e
    return FormationMultiEnv(**kwargs)


def raw_env(**kwargs):
    """The FormationMulti6DOF AEC env (PettingZoo's ``raw_env``): :func:`parallel_env` through
    ``pettingzoo.utils.parallel_to_aec`` (which adds PettingZoo's ``OrderEnforcingWrapper``).
    The agents act one at a time in ``possible_agents`` order; the physics steps once all live
    agents have acted (each gets its reward then). Keywords as :func:`parallel_env`."""
    from pettingzoo.utils import parallel_to_aec

    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs):
    """The FormationMulti6DOF AEC env, as PettingZoo's own ``env()`` (:func:`raw_env`: no other
    wrapper is needed; out-of-range finite actions are clipped by the env). Keywords as
    :func:`parallel_env`."""
    return raw_env(**kwargs)
