"""The 3-D replay of FormationDock6DOF-v0 episodes (issue 25): :func:`write_dock_rerun`, what
``formation-evaluate dock --env FormationDock6DOF-v0 --rerun FILE.rrd`` writes (through
:func:`agents.replay.write_replays`; open it with ``rerun FILE.rrd``).

The env puts its physical state in every info while its batch's ``info_state`` is on
(:func:`agents.replay.record_states`, which formation-evaluate calls for a replay); the replay
draws the recorded states of the evaluated episodes, without playing them again. The root is
the LVLH frame of the target (the leader) [m], x up; ``episode_<i>/target`` turns it into the
target's body axes, the frame of the docking task (the port offset, the corridor, the axial
distance and the lateral offset are all target body axes), and everything below it is in
them:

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
``--video`` is refused for it (:func:`agents.replay.video_problem`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from agents.replay_scene import (
    APPLICATION_ID,
    FOLLOWER_COLOR,
    FORCE_COLOR,
    KEEP_OUT_COLOR,
    LEADER_COLOR,
    TORQUE_COLOR,
    box_half_sizes,
    plot_options,
    xyzw,
)
from agents.rollout import Episode


class DockScene(NamedTuple):
    """What a docking replay draws with: the env's
    :class:`~formation_env.dock.batch.DockParams` ``dp`` (configuration, geometry, ``dt``) and
    whether the recorded actions are the env's (``inputs``; False for a residual run)."""

    dp: Any
    inputs: bool = True


_CHASER_COLOR = FOLLOWER_COLOR
_TARGET_BODY_COLOR = LEADER_COLOR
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

    kept = [(i, ep) for i, ep in enumerate(episodes) if _dock_replayable(ep)]
    d = dp.config.docking
    scenario = dp.config.physics()
    chaser_half = port_box(scenario.follower.inertia, d.chaser_port_position, d.chaser_port_axis)
    if arrow_length is None:
        arrow_length = 4.0 * float(chaser_half.max())
    rec = rr.RecordingStream(APPLICATION_ID)
    rec.save(path, default_blueprint=dock_blueprint([i for i, _ in kept], inputs))
    if name:
        rec.send_recording_name(name)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_X_UP, static=True)
    for i, ep in kept:
        _log_dock_episode(rec, f"episode_{i}", i, ep, dp, chaser_half, inputs, arrow_length)
    rec.flush()
    rec.disconnect()
    return len(kept)


def dock_blueprint(episodes: list[int], inputs: bool = True, eye=None,
                   collapse_panels: bool = False, legends: bool = True):
    """The blueprint of a docking recording of the episodes numbered ``episodes``: the 3-D
    scene (LVLH) over the events' text log, beside one plot per quantity of
    :data:`_DOCK_SERIES_UNITS` (every episode a line, with the limits of lateral offset and
    closing speed; no input plots without ``inputs``). ``eye``: the 3-D view's
    ``rerun.blueprint.EyeControls3D`` (default: the viewer's); ``collapse_panels``: hide the
    viewer's side and time panels; ``legends``: the plots' legends (the screenshots of
    benchmarks/replay_screenshot.py collapse the panels and hide the legends). Every plot shows
    the whole episode."""
    import rerun.blueprint as rrb

    plots = []
    for quantity, unit in _DOCK_SERIES_UNITS:
        if quantity.endswith("_norm") and not inputs:
            continue
        series = [quantity] + ([_LIMITS[quantity]] if quantity in _LIMITS else [])
        plots.append(rrb.TimeSeriesView(name=f"{quantity} [{unit}]", contents=[
            f"/episode_{i}/{s}" for i in episodes for s in series], **plot_options(legends)))
    scene = rrb.Vertical(rrb.Spatial3DView(name="LVLH (target body below it)", origin="/",
                                           eye_controls=eye),
                         rrb.TextLogView(name="events", origin="/"), row_shares=[5, 1])
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Vertical(*plots), column_shares=[2, 1]),
                         collapse_panels=collapse_panels)


def _log_target_scene(rec, target: str, dp, chaser_half, axes) -> None:
    """The static scene below ``target`` (target body axes): the target's box, the port axis,
    the corridor and its reach, the keep-out sphere and the docked pose."""
    import rerun as rr

    from formation_env.task import docking as T

    g = dp.geometry
    rec.log(f"{target}/box", rr.Boxes3D(
        half_sizes=[port_box(dp.config.physics().leader.inertia, g.r_t, g.a_t)],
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
        fill_mode="majorwireframe"), static=True)
    if g.keep_out > 0.0:
        r = g.keep_out
        rec.log(f"{target}/keep_out", rr.Ellipsoids3D(
            half_sizes=[[r, r, r]], colors=[KEEP_OUT_COLOR],
            fill_mode="transparentfillmajorwireframe"), static=True)
    docked = g.r_t - T.dcm(g.q_dock) @ g.r_c  # the chaser's centre of mass when docked
    rec.log(f"{target}/docked", rr.Transform3D(
        translation=docked, quaternion=xyzw(T.dcm(g.q_dock)[None])[0]), axes, static=True)
    rec.log(f"{target}/docked/box", rr.Boxes3D(
        half_sizes=[chaser_half], colors=[_DOCKED_COLOR],
        fill_mode="transparentfillmajorwireframe"), static=True)


def _log_dock_episode(rec, root: str, index: int, ep: Episode, dp, chaser_half, inputs: bool,
                      arrow_length: float) -> None:
    """Log one docking episode under the entity path ``root`` (see the module docstring)."""
    import rerun as rr

    from formation_env.dynamics import layout as L
    from formation_env.task import docking as T

    g, dt = dp.geometry, dp.dt
    states = np.ascontiguousarray(ep.states, dtype=np.float64)
    n = len(states)
    ps = T.port_state(states, np.repeat(dp.model, n, 0), g)
    times = [rr.TimeColumn("sim_time", duration=dt * np.arange(n))]
    target, box = f"{root}/target", 2.0 * float(chaser_half.max())
    axes = rr.TransformAxes3D(0.75 * box)
    # the target: its attitude in LVLH; below it everything in target body axes
    if g.lvlh:
        rec.log(target, rr.Transform3D(), axes, static=True)
    else:
        rec.log(target, axes, static=True)
        rec.send_columns(target, indexes=times,
                         columns=rr.Transform3D.columns(quaternion=xyzw(ps.R_lb)))
    _log_target_scene(rec, target, dp, chaser_half, axes)
    # the chaser (chaser body -> target body) and its paths
    chaser = f"{target}/chaser"
    p_b = T.mtv(ps.R_lb, states[:, L.P])
    rec.log(chaser, axes, static=True)
    rec.send_columns(chaser, indexes=times, columns=rr.Transform3D.columns(
        translation=p_b, quaternion=xyzw(ps.R_r)))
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
    parts = {"force": (U[:, :3], limits[0], FORCE_COLOR),
             "torque": (U[:, 3:], limits[1], TORQUE_COLOR)}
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
