"""The 3-D replays of formation-evaluate (issue 25): ``--rerun FILE.rrd`` (read back with
rerun's own chunk reader: the entities and their rows) and ``--video FILE.mp4`` (its frames,
read back with imageio), the recording of ``run_episodes(record=True)``, and the flags' errors.
The file tests need the replay extra (they skip without it); PD on 20-step episodes."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import yaml

from agents import replay
from agents.evaluate import main

STEPS = 20
SHORT = ["--no-plots", "--no-floor", "--env-kwargs", f"max_episode_steps:{STEPS}"]


def _rows(path):
    """(rows per entity path of the temporal chunks, the entity paths with static data, the
    timelines) of the recording at ``path``."""
    import rerun as rr

    rows, static, timelines = Counter(), set(), set()
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            rows[chunk.entity_path] += chunk.num_rows
            timelines.update(chunk.timeline_names)
    return rows, static, timelines


def test_rerun_recording_holds_every_episode(tmp_path):
    pytest.importorskip("rerun")
    path = tmp_path / "replays" / "pd.rrd"  # the folder is made
    main(["pd", "-n", "2", "-o", str(tmp_path), *SHORT, "--rerun", str(path)])
    lengths = [int(e["length"]) for e in
               yaml.safe_load((tmp_path / "evaluation.yml").read_text())["episodes"]]
    assert lengths == [STEPS, STEPS]
    rows, static, timelines = _rows(path)
    assert timelines == {"sim_time"}
    for i, steps in enumerate(lengths):
        root = f"/episode_{i}"
        # the start and the end of each step
        for name in ("follower", "target", "position_error", "attitude_error", "speed",
                     "delta_v"):
            assert rows[f"{root}/{name}"] == steps + 1, name
        # the input held over each step
        for name in ("force", "torque", "force_norm", "torque_norm"):
            assert rows[f"{root}/{name}"] == steps, name
        assert {f"{root}/{name}" for name in ("leader", "leader/box", "follower/box",
                                              "target/box", "keep_out", "trajectory")} <= static
        assert f"{root}/leader" not in rows  # the default scenario holds the leader on LVLH
    assert not [p for p in rows if not p.startswith(("/episode_0/", "/episode_1/"))]


def test_rerun_times_are_seconds(tmp_path):
    rr = pytest.importorskip("rerun")
    path = tmp_path / "pd.rrd"
    main(["pd", "-n", "1", "-o", str(tmp_path), *SHORT, "--rerun", str(path)])
    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        if chunk.entity_path == "/episode_0/follower" and not chunk.is_static:
            ns = chunk.to_record_batch().column("sim_time").cast("int64").to_numpy()
            np.testing.assert_array_equal(ns, 1e9 * np.arange(STEPS + 1))  # dt = 1 s


def test_video_has_a_frame_per_state(tmp_path):
    pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio

    path = tmp_path / "pd.mp4"
    main(["pd", "-n", "2", "-o", str(tmp_path), *SHORT, "--video", str(path)])
    reader = imageio.get_reader(path)
    try:
        assert reader.count_frames() == STEPS + 1  # the reset frame and one per step
        assert reader.get_data(0).shape == (480, 960, 3)
    finally:
        reader.close()


def test_recording_leaves_the_results_alone():
    """record=True adds the replay fields and changes no metric; without it they are None."""
    from agents import CONTROLLERS
    from agents.envs import make_venv
    from agents.rollout import evaluate

    results = {}
    for record in (False, True):
        venv = make_venv("Formation6DOF-v0", 2, "auto", 7, {"max_episode_steps": STEPS})
        try:
            _, episodes, metrics = evaluate(CONTROLLERS["pd"](venv), venv, record=record)
        finally:
            venv.close()
        results[record] = episodes, metrics
    (plain, m_plain), (rec, m_rec) = results[False], results[True]
    assert m_plain == m_rec
    assert all(ep.targets is None and ep.inputs is None for ep in plain)
    for ep in rec:
        assert ep.targets.shape == (STEPS + 1, 7) and ep.inputs.shape == (STEPS, 6)
        assert ep.start_errors.shape == (2,) and ep.delta_v_path.shape == (STEPS,)
        assert ep.delta_v_path[-1] == pytest.approx(ep.delta_v)
        np.testing.assert_array_equal(ep.targets[-1, :3], ep.target_p)


@pytest.mark.parametrize("mode", ["lvlh", "inertial"])
def test_attitudes_are_the_renderers(mode):
    from formation_env.dynamics import layout as L
    from formation_env.render import body_axes_in_lvlh, leader_body_in_lvlh

    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, L.STATE_SIZE))
    x[:, L.R_L] *= 7e6
    x[:, L.V_L] *= 7e3
    for q in (L.Q_L, L.Q_R):
        x[:, q] /= np.linalg.norm(x[:, q], axis=1, keepdims=True)
    leader, follower = replay.attitudes(x, mode)
    for k in range(len(x)):
        np.testing.assert_allclose(leader[k], leader_body_in_lvlh(x[k], mode), atol=1e-12)
        np.testing.assert_allclose(follower[k], body_axes_in_lvlh(x[k], mode), atol=1e-12)


def test_box_has_the_inertias_proportions():
    half = replay.box_half_sizes((0.06, 0.06, 0.003), 2.0)
    assert half.max() == pytest.approx(1.0)  # the largest edge: 2 m
    J = 100.0 / 12.0 * np.array([half[1] ** 2 + half[2] ** 2, half[0] ** 2 + half[2] ** 2,
                                 half[0] ** 2 + half[1] ** 2])  # a uniform box's (any mass)
    np.testing.assert_allclose(J / J[0], np.array([0.06, 0.06, 0.003]) / 0.06, rtol=1e-12)


def _one_line_error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as err:
        main(argv)
    text = str(err.value)
    assert text.startswith("error: ") and "\n" not in text
    assert capsys.readouterr().out == ""
    return text


@pytest.mark.parametrize("flag", ["--rerun", "--video"])
def test_replay_file_flags(capsys, tmp_path, flag):
    suffix = ".rrd" if flag == "--rerun" else ".mp4"
    folder = tmp_path / f"a{suffix}"
    folder.mkdir()
    text = _one_line_error(capsys, ["pd", flag, str(folder)])
    assert flag in text and "folder" in text
    text = _one_line_error(capsys, ["pd", flag, str(tmp_path / "x.txt")])
    assert flag in text and suffix in text


@pytest.mark.parametrize("flag, kind", [("--rerun", "rerun"), ("--video", "video")])
def test_replay_without_the_extra(capsys, tmp_path, monkeypatch, flag, kind):
    monkeypatch.setattr(replay, "missing", lambda k: list(replay.NEEDS[k]))
    suffix = ".rrd" if kind == "rerun" else ".mp4"
    text = _one_line_error(capsys, ["pd", flag, str(tmp_path / f"x{suffix}")])
    assert flag in text and 'pip install "formation-env[replay]"' in text
    assert not (tmp_path / f"x{suffix}").exists()


# --- FormationDock6DOF ------------------------------------------------------------------------
DOCK = ["--env", "FormationDock6DOF-v0"]


def _static_column(path, entity, column):
    """The first row of ``column`` of the static chunk of ``entity`` in the recording."""
    import rerun as rr

    for chunk in rr.chunk.RrdReader(path).stream().to_chunks():
        if chunk.is_static and chunk.entity_path == entity:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                return batch.column(column).to_pylist()[0]
    raise AssertionError(f"no static {column} at {entity}")


def test_dock_recording_holds_the_scene(tmp_path):
    """formation-evaluate dock --env FormationDock6DOF-v0 --rerun: per episode the target's
    corridor, keep-out sphere and port axis, the chaser's pose at every state and its
    trajectory (T + 1 points), the docking errors and their limits, the applied inputs and
    the start and end as text."""
    pytest.importorskip("rerun")
    path = tmp_path / "dock.rrd"
    main(["dock", *DOCK, "-n", "2", "-o", str(tmp_path), *SHORT, "--rerun", str(path)])
    lengths = [int(e["length"]) for e in
               yaml.safe_load((tmp_path / "evaluation.yml").read_text())["episodes"]]
    assert lengths == [STEPS, STEPS]  # the controller does not dock in 20 s: the time limit
    rows, static, timelines = _rows(path)
    assert timelines == {"sim_time"}
    for i, steps in enumerate(lengths):
        root = f"/episode_{i}"
        target = f"{root}/target"
        assert {f"{target}/{name}" for name in (
            "box", "port_axis", "corridor", "corridor/lines", "corridor_reach", "keep_out",
            "docked", "docked/box", "chaser/box", "chaser/port_axis", "trajectory",
            "port_path")} | {target} <= static
        assert target not in rows  # the default target is held on LVLH
        for name in ("target/chaser", "axial", "lateral", "lateral_limit", "closing_speed",
                     "speed_limit", "attitude_error", "rate", "range", "delta_v"):
            assert rows[f"{root}/{name}"] == steps + 1, name
        for name in ("target/chaser/force", "target/chaser/torque", "force_norm",
                     "torque_norm"):
            assert rows[f"{root}/{name}"] == steps, name
        assert rows[f"{root}/events"] == 2  # the start and the end
        strips = _static_column(path, f"{target}/trajectory", "LineStrips3D:strips")
        assert len(strips) == 1 and len(strips[0]) == steps + 1
        corridor = _static_column(path, f"{target}/corridor", "Mesh3D:vertex_positions")
        assert len(corridor) == 2 * 48
    assert not [p for p in rows if not p.startswith(("/episode_0/", "/episode_1/"))]


class _FullThrust:
    """Full thrust along the chaser's +y (its port axis, at the start toward the target)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        action = np.zeros((len(obs), 6), dtype=np.float32)
        action[:, 1] = 1.0
        return action, state


@pytest.mark.parametrize("shield", [False, True])
def test_dock_replay_has_the_envs_inputs_and_outcome(shield):
    """The replay's applied commands (the shield's where it is on) give the env's delta-v,
    and the outcome text names the termination reason (full thrust: the speed limit)."""
    from agents import replay_dock
    from agents.envs import make_venv
    from agents.rollout import evaluate

    venv = make_venv("FormationDock6DOF-v0", 1, "auto", 3,
                     {"docking": {"shield": shield, "max_episode_steps": 80}})
    try:
        replay.record_states(venv)
        spec = replay.spec_of(venv)
        _, (ep,), _ = evaluate(_FullThrust(), venv, record=True)
    finally:
        venv.close()
    assert isinstance(spec, replay.DockScene) and spec.inputs
    assert ep.states.shape == (len(ep.t) + 1, 26)
    a = replay_dock.dock_commands(ep.states, ep.actions, spec.dp)
    dv = np.sum(spec.dp.scale[0] * np.linalg.norm(a[:, :3], axis=1)) * spec.dp.dt / spec.dp.mass
    assert dv == pytest.approx(ep.delta_v, rel=1e-12)
    level, text = replay_dock.dock_outcome(ep)
    if shield:  # the shield brakes: no violation, the time limit
        assert ep.final_info["shield_interventions"] > 0 and not np.allclose(a, ep.actions)
        assert (level, text) == ("WARN", "time limit at t = 80 s")
    else:
        np.testing.assert_array_equal(a, ep.actions)
        assert ep.final_info["termination"] == "speed" and len(ep.t) < 80
        assert level == "ERROR" and ": speed" in text


def test_dock_tumbling_target_turns_in_lvlh(tmp_path):
    """A tumbling target's attitude is logged at every state (the scene below it turns)."""
    pytest.importorskip("rerun")
    path = tmp_path / "tumbling.rrd"
    main(["dock", *DOCK, "-n", "1", "-o", str(tmp_path), "--no-plots", "--no-floor",
          "--env-kwargs", "docking:{target_attitude: tumbling, max_episode_steps: 5}",
          "--rerun", str(path)])
    rows, static, _ = _rows(path)
    assert rows["/episode_0/target"] == 6 and rows["/episode_0/target/chaser"] == 6
    assert "/episode_0/target/corridor" in static


def test_dock_info_state_is_opt_in():
    import gymnasium as gym

    import formation_env  # noqa: F401  (registers the envs)

    env = gym.make("FormationDock6DOF-v0")
    _, info = env.reset(seed=1)
    assert "state" not in info and "state" not in env.step(np.zeros(6, np.float32))[4]
    batch = env.unwrapped.batch
    batch.info_state = True
    _, info = env.reset(seed=1)
    np.testing.assert_array_equal(info["state"], batch.x[0])
    step_info = env.step(np.zeros(6, np.float32))[4]
    np.testing.assert_array_equal(step_info["state"], batch.x[0])
    assert not np.array_equal(step_info["state"], info["state"])


def test_dock_video_is_refused(capsys, tmp_path):
    text = _one_line_error(capsys, ["dock", *DOCK, "-n", "1", "-o", str(tmp_path), *SHORT,
                                    "--video", str(tmp_path / "dock.mp4")])
    assert "--video" in text and "no rgb_array renderer" in text and "--rerun" in text
    assert not (tmp_path / "dock.mp4").exists() and not (tmp_path / "evaluation.yml").exists()
