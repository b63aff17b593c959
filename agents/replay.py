"""3-D replays of evaluated episodes (issue 25): a Rerun recording of every episode
(:func:`write_rerun`, ``formation-evaluate TARGET --rerun FILE.rrd``; open it with
``rerun FILE.rrd``) and an mp4 video of one (:func:`write_video`, ``--video FILE.mp4``).

Both replay the :class:`~agents.rollout.Episode` objects of ``run_episodes(..., record=True)``
-- the recorded true states, targets and commanded inputs -- so they show exactly the
evaluated episodes, without playing them again. Both need the ``replay`` extra (rerun-sdk;
imageio with imageio-ffmpeg): :data:`REPLAY_HINT`. :func:`write_replays` is formation-evaluate's
entry: the Formation envs' recording and video (here), FormationDock6DOF-v0's recording
(:mod:`agents.replay_dock`; the docking env has no renderer, so no video).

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

The video: :func:`write_video` draws an episode with the env's own ``rgb_array`` renderer
(:class:`formation_env.render.FormationRenderer`, what ``env.render()`` draws, the same
pixels), one frame per recorded state: the reset frame and one per step, T + 1 frames, at the
env's ``render_fps`` (10 frames a second) unless told.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from agents.replay_dock import DockScene, write_dock_rerun
from agents.replay_scene import (
    APPLICATION_ID,
    FOLLOWER_COLOR,
    FORCE_COLOR,
    KEEP_OUT_COLOR,
    LEADER_COLOR,
    TARGET_COLOR,
    TORQUE_COLOR,
    box_half_sizes,
    plot_options,
    xyzw,
)
from agents.rollout import Episode

#: the hint where the ``replay`` extra (rerun-sdk, imageio, imageio-ffmpeg) is missing
REPLAY_HINT = ('pip install "formation-env[replay]" (in a source checkout: '
               'pip install -e ".[replay]")')
#: the modules each replay needs: ``--rerun``'s and ``--video``'s
NEEDS = {"rerun": ("rerun",), "video": ("imageio", "imageio_ffmpeg")}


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

    kept = [(i, ep) for i, ep in enumerate(episodes) if _replayable(ep)]
    if arrow_length is None:
        from formation_env.dynamics import layout as L

        reach = max((max(np.abs(ep.states[:, L.P]).max(), np.abs(ep.targets[:, :3]).max())
                     for _, ep in kept), default=0.0)
        arrow_length = max(0.1 * reach, box_size)
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.save(path, default_blueprint=blueprint([i for i, _ in kept]))
    if name:
        rec.send_recording_name(name)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_X_UP, static=True)
    for i, ep in kept:
        _log_episode(rec, f"episode_{i}", ep, config, dt, box_size, arrow_length)
    rec.flush()
    rec.disconnect()
    return len(kept)


def blueprint(episodes: list[int], eye=None, collapse_panels: bool = False,
              legends: bool = True):
    """The blueprint of a Formation recording of the episodes numbered ``episodes``: the 3-D
    scene (LVLH) beside one plot per quantity of :data:`_SERIES_UNITS`, every episode a line.
    ``eye``, ``collapse_panels``, ``legends``: as for :func:`dock_blueprint`."""
    import rerun.blueprint as rrb

    plots = (rrb.TimeSeriesView(name=f"{quantity} [{unit}]",
                                contents=[f"/episode_{i}/{quantity}" for i in episodes],
                                **plot_options(legends))
             for quantity, unit in _SERIES_UNITS)
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(name="LVLH", origin="/", eye_controls=eye), rrb.Vertical(*plots),
        column_shares=[2, 1]), collapse_panels=collapse_panels)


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
                         columns=rr.Transform3D.columns(quaternion=xyzw(leader)))
    rec.log(f"{root}/leader/box", rr.Boxes3D(
        half_sizes=[box_half_sizes(scenario.leader.inertia, box_size)], colors=[LEADER_COLOR],
        fill_mode="solid", labels=["leader"]), static=True)
    r = float(task.keep_out_radius)
    rec.log(f"{root}/keep_out", rr.Ellipsoids3D(
        half_sizes=[[r, r, r]], colors=[KEEP_OUT_COLOR], fill_mode="transparentfillmajorwireframe",
        labels=["keep-out"]), static=True)

    rec.log(f"{root}/follower", axes, static=True)
    rec.send_columns(f"{root}/follower", indexes=times, columns=rr.Transform3D.columns(
        translation=p, quaternion=xyzw(follower)))
    rec.log(f"{root}/follower/box", rr.Boxes3D(
        half_sizes=[box_half_sizes(scenario.follower.inertia, box_size)],
        colors=[FOLLOWER_COLOR], fill_mode="solid", labels=["follower"]), static=True)
    rec.log(f"{root}/trajectory", rr.LineStrips3D([p], colors=[FOLLOWER_COLOR]), static=True)

    rec.log(f"{root}/target", axes, static=True)
    rec.send_columns(f"{root}/target", indexes=times, columns=rr.Transform3D.columns(
        translation=targets[:, :3], quaternion=xyzw(leader @ _dcm(targets[:, 3:7]))))
    rec.log(f"{root}/target/box", rr.Boxes3D(
        half_sizes=[box_half_sizes(scenario.follower.inertia, box_size)],
        colors=[TARGET_COLOR], fill_mode="transparentfillmajorwireframe", labels=["target"]),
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
    colors = {"force": FORCE_COLOR, "torque": TORQUE_COLOR}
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


