"""3-D replays of evaluated episodes (issue 25): a Rerun recording of every episode
(:func:`write_rerun`, ``formation-evaluate TARGET --rerun FILE.rrd``; open it with
``rerun FILE.rrd``) and an mp4 video of one (:func:`write_video`, ``--video FILE.mp4``).

Both replay the :class:`~agents.rollout.Episode` objects of ``run_episodes(..., record=True)``
-- the recorded true states, targets and commanded inputs -- so they show exactly the
evaluated episodes, without playing them again. Both need the ``replay`` extra (rerun-sdk;
imageio with imageio-ffmpeg): :data:`REPLAY_HINT`.

The recording (one recording, application id ``formation-evaluate``, one entity subtree per
episode, so that every episode lies in the same LVLH scene and in the same plots, each one can
be hidden or shown on its own in the viewer's tree; the ``sim_time`` timeline [s]; rows at
``k dt``: the start ``k = 0``, then the end of each step). All 3-D entities are in the leader's
LVLH frame [m] (x radial, up in the view; y along-track; z orbit normal):

* ``episode_<i>/leader`` -- Transform3D: the leader's body attitude relative to LVLH (identity,
  static, when the scenario holds the leader on LVLH; else T + 1 rows), with its axes;
  ``episode_<i>/leader/box`` its box (Boxes3D, static);
* ``episode_<i>/keep_out`` -- the task's keep-out (collision) sphere around the leader,
  ``task.keep_out_radius`` (Ellipsoids3D, static, translucent);
* ``episode_<i>/follower`` -- Transform3D at p with the follower's body attitude in LVLH, T + 1
  rows, with its axes; ``episode_<i>/follower/box`` its box (Boxes3D, static);
* ``episode_<i>/trajectory`` -- the follower's whole path p (LineStrips3D, static);
* ``episode_<i>/target`` -- Transform3D at p_d with the desired attitude q_d (relative to the
  leader's body, drawn in LVLH), T + 1 rows; ``episode_<i>/target/box`` a translucent box;
* ``episode_<i>/force``, ``episode_<i>/torque`` -- Arrows3D at p in LVLH axes, T rows (row k at
  ``k dt``: the input held over step k): the commanded force and torque as a fraction of the
  actuator limits times ``arrow_length`` metres (absent for a residual run, whose commanded
  input is not recorded);
* ``episode_<i>/position_error`` [m], ``attitude_error`` [deg], ``speed`` (|v|, relative, [m/s])
  and ``delta_v`` (spent so far, [m/s]) -- Scalars, T + 1 rows; ``force_norm`` [N] and
  ``torque_norm`` [N m] -- the commanded inputs' norms, T rows (not for a residual run).

The saved blueprint shows the 3-D scene beside one plot per quantity, every episode a line.
The boxes are uniform boxes with the principal moments of each spacecraft's inertia, the
largest edge ``box_size`` metres (the configured inertias are those of small bodies, which
would vanish at the scale of the formation).

Docking (``FormationDock6DOF-v0``, :func:`write_dock_rerun`; ``formation-evaluate dock --env
FormationDock6DOF-v0 --rerun FILE.rrd``): the env puts its physical state in every info while
its batch's ``info_state`` is on (:func:`record_states`, which formation-evaluate calls for a
replay). The root is the LVLH frame of the target (the leader) [m], x up; ``episode_<i>/target``
turns it into the target's body axes, the frame of the docking task (the port offset, the
corridor, the axial distance and the lateral offset are all target body axes), and everything
below it is in them:

* ``episode_<i>/target`` -- Transform3D: the target body's attitude relative to LVLH (identity,
  static, for a target held on LVLH; else T + 1 rows), with its axes; ``target/box`` its box,
  its port on the face (Boxes3D, static);
* ``target/port_axis`` -- the port axis a_t from the port, ``corridor_range`` long (Arrows3D);
  ``target/corridor`` -- the approach corridor, the frustum ``lateral <= gate_lateral + s
  tan(half-angle)`` up to the sphere of ``corridor_range`` about the port (Mesh3D,
  translucent), ``target/corridor/lines`` its rims and 8 side lines (LineStrips3D);
  ``target/corridor_reach`` that sphere, ``target/keep_out`` the keep-out sphere about the
  target's centre of mass (Ellipsoids3D; all static);
* ``target/docked`` -- the docked pose of the chaser (Transform3D, ``docked_quaternion``) with a
  translucent box ``target/docked/box`` (static);
* ``target/chaser`` -- Transform3D: the chaser's centre of mass and attitude (chaser body ->
  target body), T + 1 rows, with its axes; ``chaser/box`` its box and ``chaser/port_axis`` its
  port axis (static); ``chaser/force``, ``chaser/torque`` -- the applied force and torque
  (chaser body axes: the thrusters'; after the action map and the shield, recomputed by
  :func:`dock_commands`), an input at its per-axis limit ``arrow_length`` metres long, T rows;
* ``target/trajectory`` -- the chaser's centre of mass path and ``target/port_path`` its port's
  path (LineStrips3D, T + 1 points each, static);
* ``episode_<i>/axial``, ``lateral`` (with ``lateral_limit``, the corridor's lateral bound at
  that axial distance; it binds within ``corridor_range``), ``range`` [m], ``closing_speed``
  (with ``speed_limit``) [m/s], ``attitude_error`` (from the docked attitude) [deg], ``rate``
  (|w_r|) [deg/s], ``delta_v`` [m/s] -- Scalars, T + 1 rows; ``force_norm`` [N],
  ``torque_norm`` [N m], T rows (no inputs, arrows or delta-v for a residual run);
* ``episode_<i>/events`` -- TextLog: the start (range, axial, lateral, attitude error) and the
  end: docked (with the contact's lateral offset and closing speed), the termination reason
  (``collision``, ``keep_out``, ``corridor``, ``speed``, ...), or the time limit.

The last state of an episode that ends inside a step is the state at the end of the substep of
the event (what the env's info reports), drawn at ``T dt``. The docking env has no renderer:
``--video`` is refused for it (:func:`video_problem`).

The video: :func:`write_video` draws an episode with the env's own ``rgb_array`` renderer
(:class:`formation_env.render.FormationRenderer`, what ``env.render()`` draws, the same
pixels), one frame per recorded state: the reset frame and one per step, T + 1 frames, at the
env's ``render_fps`` (10 frames a second) unless told.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from agents.rollout import Episode

#: the hint where the ``replay`` extra (rerun-sdk, imageio, imageio-ffmpeg) is missing
REPLAY_HINT = ('pip install "formation-env[replay]" (in a source checkout: '
               'pip install -e ".[replay]")')
#: the modules each replay needs: ``--rerun``'s and ``--video``'s
NEEDS = {"rerun": ("rerun",), "video": ("imageio", "imageio_ffmpeg")}

_LEADER_COLOR = (120, 140, 160)
_FOLLOWER_COLOR = (230, 120, 40)
_TARGET_COLOR = (60, 170, 90, 90)
_KEEP_OUT_COLOR = (220, 40, 40, 50)
_FORCE_COLOR = (230, 60, 200)
_TORQUE_COLOR = (60, 120, 230)


def missing(kind: str) -> list[str]:
    """The modules of the replay ``kind`` (``"rerun"`` or ``"video"``, see :data:`NEEDS`)
    that are not installed (found without importing them)."""
    return [m for m in NEEDS[kind] if importlib.util.find_spec(m) is None]


def file_problem(flag: str, path: Path | None) -> str | None:
    """What is wrong with ``path`` as the file of ``flag`` (``--rerun``: an .rrd file,
    ``--video``: an .mp4 file, and the replay extra installed), None where nothing is (or
    ``path`` is None): the one-line error of formation-evaluate."""
    if path is None:
        return None
    kind, suffix = {"--rerun": ("rerun", ".rrd"), "--video": ("video", ".mp4")}[flag]
    if path.is_dir():
        return f"{flag} must be a {suffix} file, {str(path)!r} is a folder"
    if path.suffix.lower() != suffix:
        return f"{flag} must name a {suffix} file, got {str(path)!r}"
    absent = missing(kind)
    if absent:
        return f"{flag} needs the replay extra ({', '.join(absent)} missing): {REPLAY_HINT}"
    return None


def spec_of(venv):
    """What the replays draw the episodes of ``venv`` with: the
    :class:`~formation_env.envs.spec.AdapterSpec` (configuration, ``dt``) of a Formation venv,
    the :class:`DockScene` of a FormationDock6DOF venv; None for other envs."""
    from agents.controllers import PlantSource

    try:
        return PlantSource(venv).spec
    except TypeError:
        pass
    from agents.dock_controllers import batch_of

    try:
        dp = batch_of(venv).dp
    except ValueError:
        return None
    return DockScene(dp, not _is_residual(venv))


def record_states(venv) -> None:
    """Have the envs of ``venv`` put their physical state in every info (what the replays
    draw): a FormationDock6DOF venv's batch (its ``info_state``); a Formation venv's infos
    always carry it."""
    from agents.dock_controllers import batch_of

    try:
        batch_of(venv).info_state = True
    except ValueError:
        pass


def _is_residual(venv) -> bool:
    """Whether a :class:`~agents.residual.ResidualVecEnv` wraps ``venv``'s env (its actions
    are then a correction only: the applied input is not known from them)."""
    from agents.residual import ResidualVecEnv

    while venv is not None:
        if isinstance(venv, ResidualVecEnv):
            return True
        venv = getattr(venv, "venv", None)
    return False


class DockScene(NamedTuple):
    """What a docking replay draws with: the env's
    :class:`~formation_env.dock.batch.DockParams` ``dp`` (configuration, geometry, ``dt``) and
    whether the recorded actions are the env's (``inputs``; False for a residual run)."""

    dp: Any
    inputs: bool = True


def video_problem(spec) -> str | None:
    """Why ``--video`` cannot draw the episodes of a venv of ``spec`` (of :func:`spec_of`),
    None where it can (a Formation env)."""
    if isinstance(spec, DockScene):
        return ("--video: FormationDock6DOF-v0 has no rgb_array renderer (its render_modes are "
                "empty); replay its episodes in 3-D with --rerun FILE.rrd")
    return None


def write_replays(episodes: list[Episode], spec, rerun: Path | None, video: Path | None,
                  name: str = "") -> list[Path]:
    """formation-evaluate's ``--rerun`` (:func:`write_rerun` of every episode) and ``--video``
    (:func:`write_video` of the first) of ``episodes`` in the venv of ``spec`` (of
    :func:`spec_of`; None: not a Formation env, no replay), their folders made; returns the
    paths written. A failure is reported and skipped, as for the evaluation's frames."""
    if rerun is None and video is None:
        return []
    if spec is None:
        print("  no replay: the env is neither a Formation nor a FormationDock6DOF env")
        return []
    written = []
    for path, what in ((rerun, "recording"), (video, "video")):
        if path is None:
            continue
        try:
            if what == "video" and (problem := video_problem(spec)):
                raise ValueError(problem)
            path.parent.mkdir(parents=True, exist_ok=True)
            if what == "recording" and isinstance(spec, DockScene):
                write_dock_rerun(episodes, spec.dp, path, name, inputs=spec.inputs)
            elif what == "recording":
                write_rerun(episodes, spec.config, spec.dt, path, name)
            else:
                write_video(episodes[0], spec.config, spec.dt, path)
        except (OSError, ValueError) as err:
            print(f"  no {what}: {' '.join(str(err).split())}")
            continue
        written.append(path)
    return written


def _dcm(q) -> np.ndarray:
    """R(q) (..., 3, 3) of scalar-first quaternions (..., 4)."""
    from formation_env.dynamics.frames import quat_to_dcm

    return quat_to_dcm(q)


def attitudes(states: np.ndarray, leader_attitude: str) -> tuple[np.ndarray, np.ndarray]:
    """(leader body axes, follower body axes) as LVLH columns, (T, 3, 3) each, of the states
    (T, 26): :func:`formation_env.render.leader_body_in_lvlh` and ``body_axes_in_lvlh`` over
    many rows."""
    from formation_env.dynamics import layout as L
    from formation_env.dynamics.frames import lvlh_basis

    if leader_attitude == "lvlh":
        leader = np.broadcast_to(np.eye(3), (len(states), 3, 3))
    else:
        R_il = lvlh_basis(states[:, L.R_L], states[:, L.V_L])
        leader = np.swapaxes(R_il, -1, -2) @ _dcm(states[:, L.Q_L])
    return leader, leader @ _dcm(states[:, L.Q_R])


def _xyzw(R: np.ndarray) -> np.ndarray:
    """Rerun's quaternions (x, y, z, w) of rotation matrices (T, 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat()


def box_half_sizes(inertia, size: float) -> np.ndarray:
    """Half edges (3,) [m] of a uniform box with the principal moments ``inertia`` (3,) (edge
    a_x^2 proportional to J_y + J_z - J_x), scaled so that the largest edge is ``size`` m;
    no edge under a tenth of it."""
    J = np.asarray(inertia, dtype=float)
    edges = np.sqrt(np.maximum(J.sum() - 2.0 * J, 0.0))
    edges = edges / edges.max() if edges.max() > 0 else np.ones(3)
    return 0.5 * size * np.maximum(edges, 0.1)


def _replayable(ep: Episode) -> bool:
    return ep.targets is not None and len(ep.states) == len(ep.t) + 1 and len(ep.t) > 0


def write_rerun(episodes: list[Episode], config, dt: float, path: Path, name: str = "",
                box_size: float = 1.0, arrow_length: float | None = None) -> int:
    """Write ``episodes`` (of ``run_episodes(..., record=True)`` in a Formation env of
    configuration ``config`` and control step ``dt`` [s]) as one Rerun recording to ``path``
    (the entities: the module docstring); ``name``: the recording's name. ``box_size``: the
    largest edge of the spacecraft boxes [m]; ``arrow_length``: the arrow of an input at its
    actuator limit [m] (default: a tenth of the largest |p| or |p_d| of the episodes, at least
    ``box_size``). Returns the number of episodes written (those without recorded states or
    targets are skipped)."""
    import rerun as rr
    import rerun.blueprint as rrb

    kept = [(i, ep) for i, ep in enumerate(episodes) if _replayable(ep)]
    if arrow_length is None:
        from formation_env.dynamics import layout as L

        reach = max((max(np.abs(ep.states[:, L.P]).max(), np.abs(ep.targets[:, :3]).max())
                     for _, ep in kept), default=0.0)
        arrow_length = max(0.1 * reach, box_size)
    rec = rr.RecordingStream("formation-evaluate")
    plots = (rrb.TimeSeriesView(name=f"{quantity} [{unit}]",
                                contents=[f"/episode_{i}/{quantity}" for i, _ in kept])
             for quantity, unit in _SERIES_UNITS)
    rec.save(path, default_blueprint=rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(name="LVLH", origin="/"), rrb.Vertical(*plots),
        column_shares=[2, 1])))
    if name:
        rec.send_recording_name(name)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_X_UP, static=True)
    for i, ep in kept:
        _log_episode(rec, f"episode_{i}", ep, config, dt, box_size, arrow_length)
    rec.flush()
    rec.disconnect()
    return len(kept)


#: the Scalars of each episode and their units (the plots of the saved blueprint)
_SERIES_UNITS = (("position_error", "m"), ("attitude_error", "deg"), ("speed", "m/s"),
                 ("delta_v", "m/s"), ("force_norm", "N"), ("torque_norm", "N m"))


def _log_episode(rec, root: str, ep: Episode, config, dt: float, box_size: float,
                 arrow_length: float) -> None:
    """Log one episode under the entity path ``root`` (see the module docstring)."""
    import rerun as rr

    from formation_env.dynamics import layout as L

    scenario, task = config.scenario, config.task
    states, targets = ep.states, ep.targets
    times = [rr.TimeColumn("sim_time", duration=dt * np.arange(len(states)))]
    leader, follower = attitudes(states, scenario.leader_attitude)
    p = states[:, L.P]
    axes = rr.TransformAxes3D(0.75 * box_size)

    if scenario.leader_attitude == "lvlh":
        rec.log(f"{root}/leader", rr.Transform3D(), axes, static=True)
    else:
        rec.log(f"{root}/leader", axes, static=True)
        rec.send_columns(f"{root}/leader", indexes=times,
                         columns=rr.Transform3D.columns(quaternion=_xyzw(leader)))
    rec.log(f"{root}/leader/box", rr.Boxes3D(
        half_sizes=[box_half_sizes(scenario.leader.inertia, box_size)], colors=[_LEADER_COLOR],
        fill_mode="solid", labels=["leader"]), static=True)
    r = float(task.keep_out_radius)
    rec.log(f"{root}/keep_out", rr.Ellipsoids3D(
        half_sizes=[[r, r, r]], colors=[_KEEP_OUT_COLOR], fill_mode="transparentfillmajorwireframe",
        labels=["keep-out"]), static=True)

    rec.log(f"{root}/follower", axes, static=True)
    rec.send_columns(f"{root}/follower", indexes=times, columns=rr.Transform3D.columns(
        translation=p, quaternion=_xyzw(follower)))
    rec.log(f"{root}/follower/box", rr.Boxes3D(
        half_sizes=[box_half_sizes(scenario.follower.inertia, box_size)],
        colors=[_FOLLOWER_COLOR], fill_mode="solid", labels=["follower"]), static=True)
    rec.log(f"{root}/trajectory", rr.LineStrips3D([p], colors=[_FOLLOWER_COLOR]), static=True)

    rec.log(f"{root}/target", axes, static=True)
    rec.send_columns(f"{root}/target", indexes=times, columns=rr.Transform3D.columns(
        translation=targets[:, :3], quaternion=_xyzw(leader @ _dcm(targets[:, 3:7]))))
    rec.log(f"{root}/target/box", rr.Boxes3D(
        half_sizes=[box_half_sizes(scenario.follower.inertia, box_size)],
        colors=[_TARGET_COLOR], fill_mode="transparentfillmajorwireframe", labels=["target"]),
        static=True)

    errors = np.vstack([ep.start_errors, np.c_[ep.position_error, ep.attitude_error]])
    series = {"position_error": errors[:, 0], "attitude_error": errors[:, 1],
              "speed": np.linalg.norm(states[:, L.V], axis=1),
              "delta_v": np.r_[0.0, ep.delta_v_path]}
    for quantity, values in series.items():
        rec.send_columns(f"{root}/{quantity}", indexes=times,
                         columns=rr.Scalars.columns(scalars=values))
    if ep.inputs is not None:
        _log_inputs(rec, root, ep.inputs, follower[:-1], p[:-1], config, dt, arrow_length)


def _log_inputs(rec, root, inputs, body, origins, config, dt, arrow_length) -> None:
    """The force and torque arrows (LVLH axes, at the follower) and norms of the T steps'
    commanded inputs (T, 6) [N, N m], row k at ``k dt``; ``body`` (T, 3, 3): the follower's
    body axes at each step's start, ``origins`` (T, 3) its position then [m]."""
    import rerun as rr

    actuators = config.scenario.actuators
    force, torque = inputs[:, :3], inputs[:, 3:]
    steps = [rr.TimeColumn("sim_time", duration=dt * np.arange(len(inputs)))]
    in_lvlh = {"force": body @ force[..., None] if actuators.force_frame == "body"
               else force[..., None], "torque": body @ torque[..., None]}
    limits = {"force": actuators.max_force, "torque": actuators.max_torque}
    colors = {"force": _FORCE_COLOR, "torque": _TORQUE_COLOR}
    for what, vectors in in_lvlh.items():
        vectors = vectors[..., 0]
        rec.send_columns(f"{root}/{what}", indexes=steps, columns=rr.Arrows3D.columns(
            vectors=vectors * (arrow_length / limits[what]), origins=origins))
        rec.log(f"{root}/{what}", rr.Arrows3D.from_fields(colors=[colors[what]]), static=True)
        rec.send_columns(f"{root}/{what}_norm", indexes=steps,
                         columns=rr.Scalars.columns(scalars=np.linalg.norm(vectors, axis=1)))


def write_video(ep: Episode, config, dt: float, path: Path, fps: float | None = None) -> int:
    """Write ``ep`` (of ``run_episodes(..., record=True)`` in a Formation env of configuration
    ``config``, control step ``dt`` [s]) as an H.264 mp4 at ``path``, drawn by the env's
    ``rgb_array`` renderer: one frame per recorded state, the reset frame and one per step
    (T + 1 frames, 960 x 480 pixels), ``fps`` frames a second (default: the env's
    ``render_fps``). Returns the number of frames; ValueError for an episode without recorded
    states or targets."""
    import imageio.v2 as imageio

    from formation_env.envs.formation import Formation6DOFEnv
    from formation_env.render import FormationRenderer, RenderHistory

    if not _replayable(ep):
        raise ValueError("the episode has no recorded states and targets (not a Formation env)")
    errors = np.vstack([ep.start_errors, np.c_[ep.position_error, ep.attitude_error]])
    renderer, history = FormationRenderer(config), RenderHistory()
    fps = fps or Formation6DOFEnv.metadata["render_fps"]
    try:
        with imageio.get_writer(path, fps=fps, codec="libx264", quality=7,
                                macro_block_size=16) as writer:
            for x, target, (pe, ae) in zip(ep.states, ep.targets, errors):
                history.append((x, target, pe, ae))
                writer.append_data(renderer.draw(history, dt))
    finally:
        renderer.close()
    return len(history)


# --- FormationDock6DOF ----------------------------------------------------------------------------
_CHASER_COLOR = _FOLLOWER_COLOR
_TARGET_BODY_COLOR = _LEADER_COLOR
_DOCKED_COLOR = (60, 170, 90, 90)
_CORRIDOR_COLOR = (250, 200, 40)
_PORT_PATH_COLOR = (250, 230, 120)
#: the Scalars of each docking episode and their units (the plots of the saved blueprint; a
#: plot also shows the ``*_limit`` series of its quantity)
_DOCK_SERIES_UNITS = (("axial", "m"), ("lateral", "m"), ("closing_speed", "m/s"),
                      ("attitude_error", "deg"), ("rate", "deg/s"), ("delta_v", "m/s"),
                      ("force_norm", "N"), ("torque_norm", "N m"))
_LIMITS = {"lateral": "lateral_limit", "closing_speed": "speed_limit"}


def dock_commands(states: np.ndarray, actions: np.ndarray, dp) -> np.ndarray:
    """The commands (T, 6) (units of the limits) the docking env applied in the T steps of an
    episode: its action map and, with ``docking.shield`` on, the shield
    (:func:`formation_env.dock.shield.filter_commands`) of the actions (T, 6) the env got, at
    the states (T + 1, 26) (each step's from its start state), as
    :meth:`formation_env.dock.batch.DockBatch.step` computes them (rows are independent: the
    same bits as in the env's batch)."""
    from formation_env.dock import shield as dock_shield
    from formation_env.task import docking as T

    a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
    if dp.k != 1.0:
        a = np.sign(a) * np.abs(a) ** dp.k
    if dp.config.docking.shield and len(a):
        x = np.ascontiguousarray(states[:-1])
        model = np.repeat(dp.model, len(x), 0)
        a = dock_shield.filter_commands(x, T.port_state(x, model, dp.geometry), a, dp).applied
    return a


def port_box(inertia, port, axis, fallback: float = 2.0) -> np.ndarray:
    """Half edges (3,) [m] of a spacecraft's box (:func:`box_half_sizes`' proportions) whose
    face holds its port: the box reaches the distance ``port . axis`` along the port's
    ``axis`` (body axes); the largest edge ``fallback`` m where the port is not in front of
    the centre of mass."""
    half = box_half_sizes(inertia, 1.0)
    reach = float(np.dot(port, axis))
    extent = float(np.abs(half * np.asarray(axis, dtype=float)).sum())
    return half * (reach / extent if reach > 0.0 and extent > 0.0 else fallback)


def corridor_mesh(g, segments: int = 48) -> tuple[np.ndarray, np.ndarray, float]:
    """The approach corridor of the docking Geometry ``g`` (target body axes): the frustum
    ``s >= 0, lateral <= gate_lateral + s tan(half-angle)`` about the port axis from the port,
    up to where its side leaves the sphere of ``corridor_range`` about the port (within which
    it binds): (vertices (2 segments, 3) [m], the side's triangles (2 segments, 3), that axial
    length s_max [m])."""
    t, r0, R = g.tan_c, g.gate_lateral, g.corridor_range
    s_max = (-r0 * t + np.sqrt(max(r0 * r0 * t * t - (1.0 + t * t) * (r0 * r0 - R * R), 0.0))
             ) / (1.0 + t * t)
    helper = np.array([1.0, 0.0, 0.0]) if abs(g.a_t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(g.a_t, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(g.a_t, e1)
    phi = 2.0 * np.pi * np.arange(segments) / segments
    ring = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
    vertices = np.vstack([g.r_t + s * g.a_t + (r0 + s * t) * ring for s in (0.0, s_max)])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    triangles = np.vstack([np.c_[k, k1, segments + k], np.c_[k1, segments + k1, segments + k]])
    return vertices, triangles, float(s_max)


def _dock_replayable(ep: Episode) -> bool:
    return len(ep.t) > 0 and len(ep.states) == len(ep.t) + 1


def write_dock_rerun(episodes: list[Episode], dp, path: Path, name: str = "",
                     inputs: bool = True, arrow_length: float | None = None) -> int:
    """Write ``episodes`` (of ``run_episodes(..., record=True)`` in a FormationDock6DOF env of
    :class:`~formation_env.dock.batch.DockParams` ``dp``) as one Rerun recording to ``path``
    (the entities: the module docstring); ``name``: the recording's name; ``inputs``: draw the
    applied force and torque (recomputed from the recorded actions by :func:`dock_commands`;
    False for a residual run, whose env gets more than the recorded actions);
    ``arrow_length``: the arrow of an input at its limit [m] (default: the chaser box's
    largest edge, doubled). Returns the number of episodes written (those without recorded
    states are skipped)."""
    import rerun as rr
    import rerun.blueprint as rrb

    kept = [(i, ep) for i, ep in enumerate(episodes) if _dock_replayable(ep)]
    d = dp.config.docking
    scenario = dp.config.physics()
    chaser_half = port_box(scenario.follower.inertia, d.chaser_port_position, d.chaser_port_axis)
    if arrow_length is None:
        arrow_length = 4.0 * float(chaser_half.max())
    rec = rr.RecordingStream("formation-evaluate")
    plots = []
    for quantity, unit in _DOCK_SERIES_UNITS:
        if quantity.endswith("_norm") and not inputs:
            continue
        series = [quantity] + ([_LIMITS[quantity]] if quantity in _LIMITS else [])
        plots.append(rrb.TimeSeriesView(name=f"{quantity} [{unit}]", contents=[
            f"/episode_{i}/{s}" for i, _ in kept for s in series]))
    scene = rrb.Vertical(rrb.Spatial3DView(name="LVLH (target body below it)", origin="/"),
                         rrb.TextLogView(name="events", origin="/"), row_shares=[5, 1])
    rec.save(path, default_blueprint=rrb.Blueprint(rrb.Horizontal(
        scene, rrb.Vertical(*plots), column_shares=[2, 1])))
    if name:
        rec.send_recording_name(name)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_X_UP, static=True)
    for i, ep in kept:
        _log_dock_episode(rec, f"episode_{i}", i, ep, dp, chaser_half, inputs, arrow_length)
    rec.flush()
    rec.disconnect()
    return len(kept)


def _log_dock_episode(rec, root: str, index: int, ep: Episode, dp, chaser_half, inputs: bool,
                      arrow_length: float) -> None:
    """Log one docking episode under the entity path ``root`` (see the module docstring)."""
    import rerun as rr

    from formation_env.dynamics import layout as L
    from formation_env.task import docking as T

    g, dt = dp.geometry, dp.dt
    scenario = dp.config.physics()
    states = np.ascontiguousarray(ep.states, dtype=np.float64)
    n = len(states)
    ps = T.port_state(states, np.repeat(dp.model, n, 0), g)
    times = [rr.TimeColumn("sim_time", duration=dt * np.arange(n))]
    target = f"{root}/target"
    box = 2.0 * float(chaser_half.max())
    axes = rr.TransformAxes3D(0.75 * box)

    # the target: its attitude in LVLH; below it everything in target body axes
    if g.lvlh:
        rec.log(target, rr.Transform3D(), axes, static=True)
    else:
        rec.log(target, axes, static=True)
        rec.send_columns(target, indexes=times,
                         columns=rr.Transform3D.columns(quaternion=_xyzw(ps.R_lb)))
    rec.log(f"{target}/box", rr.Boxes3D(
        half_sizes=[port_box(scenario.leader.inertia, g.r_t, g.a_t)],
        colors=[_TARGET_BODY_COLOR], fill_mode="solid", labels=["target"]), static=True)
    rec.log(f"{target}/port_axis", rr.Arrows3D(
        origins=[g.r_t], vectors=[g.a_t * g.corridor_range], colors=[_CORRIDOR_COLOR],
        labels=["port axis"]), static=True)
    vertices, triangles, _ = corridor_mesh(g)
    rec.log(f"{target}/corridor", rr.Mesh3D(
        vertex_positions=vertices, triangle_indices=triangles,
        albedo_factor=(*_CORRIDOR_COLOR, 60)), static=True)
    m = len(vertices) // 2
    rims = [np.vstack([vertices[:m], vertices[:1]]), np.vstack([vertices[m:], vertices[m:m + 1]])]
    sides = [vertices[[k, m + k]] for k in range(0, m, m // 8)]
    rec.log(f"{target}/corridor/lines", rr.LineStrips3D(
        rims + sides, colors=[_CORRIDOR_COLOR], radii=rr.Radius.ui_points(1.0)), static=True)
    R = g.corridor_range
    rec.log(f"{target}/corridor_reach", rr.Ellipsoids3D(
        centers=[g.r_t], half_sizes=[[R, R, R]], colors=[(*_CORRIDOR_COLOR, 25)],
        fill_mode="majorwireframe", labels=[f"corridor reach {R:g} m"]), static=True)
    if g.keep_out > 0.0:
        r = g.keep_out
        rec.log(f"{target}/keep_out", rr.Ellipsoids3D(
            half_sizes=[[r, r, r]], colors=[_KEEP_OUT_COLOR],
            fill_mode="transparentfillmajorwireframe", labels=[f"keep-out {r:g} m"]),
            static=True)

    # the docked pose and the chaser (chaser body -> target body)
    docked = g.r_t - T.dcm(g.q_dock) @ g.r_c
    rec.log(f"{target}/docked", rr.Transform3D(
        translation=docked, quaternion=_xyzw(T.dcm(g.q_dock)[None])[0]), axes, static=True)
    rec.log(f"{target}/docked/box", rr.Boxes3D(
        half_sizes=[chaser_half], colors=[_DOCKED_COLOR],
        fill_mode="transparentfillmajorwireframe", labels=["docked"]), static=True)
    chaser = f"{target}/chaser"
    p_b = T.mtv(ps.R_lb, states[:, L.P])
    rec.log(chaser, axes, static=True)
    rec.send_columns(chaser, indexes=times, columns=rr.Transform3D.columns(
        translation=p_b, quaternion=_xyzw(ps.R_r)))
    rec.log(f"{chaser}/box", rr.Boxes3D(
        half_sizes=[chaser_half], colors=[_CHASER_COLOR], fill_mode="solid",
        labels=["chaser"]), static=True)
    rec.log(f"{chaser}/port_axis", rr.Arrows3D(
        origins=[g.r_c], vectors=[g.a_c * box], colors=[_PORT_PATH_COLOR]), static=True)
    rec.log(f"{target}/trajectory", rr.LineStrips3D([p_b], colors=[_CHASER_COLOR]),
            static=True)
    rec.log(f"{target}/port_path", rr.LineStrips3D([ps.delta + g.r_t],
                                                   colors=[_PORT_PATH_COLOR]), static=True)

    # the docking errors and their limits
    series = {"range": ps.range, "axial": ps.s, "lateral": ps.lateral,
              "lateral_limit": g.gate_lateral + np.maximum(ps.s, 0.0) * g.tan_c,
              "closing_speed": ps.closing, "speed_limit": T.speed_limit(ps.range, g),
              "attitude_error": np.degrees(ps.theta), "rate": np.degrees(ps.rate)}
    if inputs:
        a = dock_commands(states, ep.actions, dp)
        ddv = dp.scale[0] * T.norm(a[:, :3]) * dt / dp.mass
        series["delta_v"] = np.r_[0.0, np.cumsum(ddv)]
        _log_dock_inputs(rec, root, chaser, a * dp.scale, (dp.scale[0], dp.scale[3]),
                         arrow_length, dt)
    for quantity, values in series.items():
        rec.send_columns(f"{root}/{quantity}", indexes=times,
                         columns=rr.Scalars.columns(scalars=values))
    for limit in _LIMITS.values():
        rec.log(f"{root}/{limit}", rr.SeriesLines(colors=[(150, 150, 150)], names=[limit]),
                static=True)
    _log_dock_events(rec, root, index, ep, ps, n, dt)


def _log_dock_inputs(rec, root, chaser, U, limits, arrow_length, dt) -> None:
    """The applied force and torque U (T, 6) [N, N m] (chaser body axes) as arrows at the
    chaser, row k at ``k dt`` (the input held over step k), an input at its per-axis limit
    ``limits`` (force, torque) ``arrow_length`` metres long, and their norms."""
    import rerun as rr

    steps = [rr.TimeColumn("sim_time", duration=dt * np.arange(len(U)))]
    parts = {"force": (U[:, :3], limits[0], _FORCE_COLOR),
             "torque": (U[:, 3:], limits[1], _TORQUE_COLOR)}
    for what, (vectors, limit, color) in parts.items():
        rec.send_columns(f"{chaser}/{what}", indexes=steps, columns=rr.Arrows3D.columns(
            vectors=vectors * (arrow_length / limit), origins=np.zeros_like(vectors)))
        rec.log(f"{chaser}/{what}", rr.Arrows3D.from_fields(colors=[color]), static=True)
        rec.send_columns(f"{root}/{what}_norm", indexes=steps,
                         columns=rr.Scalars.columns(scalars=np.linalg.norm(vectors, axis=1)))


def dock_outcome(ep: Episode) -> tuple[str, str]:
    """(level, text) of how a docking episode ended, from its last info: ``docked``, the
    termination reason (:data:`formation_env.task.docking.REASONS`; a violation or a
    collision), the time limit, or still running."""
    info, t_end = ep.final_info, float(ep.t[-1]) if len(ep.t) else 0.0
    at = f"t = {t_end:g} s"
    if "event_time" in info:
        at += f" ({info['event_time']:.3g} s into the last step)"
    contact = ""
    if "contact_lateral" in info:
        contact = (f": contact lateral {info['contact_lateral']:.3g} m, closing "
                   f"{info['contact_speed']:.3g} m/s")
    if ep.success:
        return "INFO", f"docked at {at}{contact}"
    reason = str(info.get("termination", "") or "")
    if reason:
        return "ERROR", f"ended at {at}: {reason}{contact}"
    if info.get("TimeLimit.truncated"):
        return "WARN", f"time limit at {at}"
    return "WARN", f"not ended at {at}"


def _log_dock_events(rec, root, index, ep, ps, n, dt) -> None:
    """The start and the end of an episode as text (``{root}/events``, TextLog)."""
    import rerun as rr

    start = (f"episode {index}: start, range {ps.range[0]:.4g} m, axial {ps.s[0]:.4g} m, "
             f"lateral {ps.lateral[0]:.4g} m, attitude error "
             f"{np.degrees(ps.theta[0]):.3g} deg")
    level, text = dock_outcome(ep)
    rec.send_columns(f"{root}/events", indexes=[rr.TimeColumn(
        "sim_time", duration=[0.0, dt * (n - 1)])], columns=rr.TextLog.columns(
            text=[start, f"episode {index}: {text}"], level=["INFO", level]))
