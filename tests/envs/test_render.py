"""Rendering: frame shape and type, determinism, frames that follow the state, a video-like
loop, human mode, and the static evaluation figures (no timing assertions here: the speed is
measured by benchmarks/render_speed.py)."""

import itertools

import matplotlib
import numpy as np
import pytest

from formation_env.config import make_config
from formation_env.dynamics import layout as L
from formation_env.dynamics.frames import quat_to_dcm
from formation_env.render import (
    FormationRenderer,
    body_axes_in_lvlh,
    clean_title,
    desired_axes_in_lvlh,
    seed_figures,
)

SHAPE = (480, 960, 3)


def _history(make, n, seed=0, **kwargs):
    """The env's render history after ``n`` steps of seeded random actions."""
    env = make(render_mode="rgb_array", **kwargs)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
    return env, list(env.unwrapped._history)


def test_frame_shape_and_dtype_fixed_over_an_episode(make):
    env, _ = _history(make, 0)
    shapes = {env.render().shape}
    rng = np.random.default_rng(1)
    for k in range(120):  # the time axis and the 3D box change on the way
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        if k % 30 == 0:
            frame = env.render()
            assert frame.dtype == np.uint8 and frame.flags.c_contiguous
            shapes.add(frame.shape)
    assert shapes == {SHAPE}
    assert frame.std() > 0


def test_frame_before_reset_and_of_an_empty_history():
    r = FormationRenderer(make_config("default"))
    frame = r.draw([], 1.0)
    assert frame.shape == SHAPE and frame.dtype == np.uint8
    r.close()


def test_custom_size():
    r = FormationRenderer(make_config("default"), size=(640, 320))
    assert r.draw([], 1.0).shape == (320, 640, 3)
    r.close()


def test_same_state_gives_identical_pixels(make):
    env_a, hist = _history(make, 60, seed=4)
    env_b, hist_b = _history(make, 60, seed=4)
    assert np.array_equal(env_a.render(), env_b.render())
    cfg = env_a.unwrapped.config
    fresh = FormationRenderer(cfg)
    used = FormationRenderer(cfg)
    # ``used`` has drawn other histories (other axis limits, other lists) before
    for k in (5, 60, 2, 30):
        used.draw(hist[:k], 1.0)
    for k in (10, 60):
        ref = fresh.draw(hist[:k], 1.0)
        assert np.array_equal(used.draw(hist[:k], 1.0), ref)
        assert np.array_equal(used.draw(list(hist_b[:k]), 1.0), ref)
    # the frame returned is a copy: drawing again does not change an earlier frame
    frame = fresh.draw(hist[:20], 1.0)
    keep = frame.copy()
    fresh.draw(hist, 1.0)
    assert np.array_equal(frame, keep)
    fresh.close()
    used.close()


def test_frame_changes_with_the_state(make):
    env, hist = _history(make, 40, seed=2)
    r = FormationRenderer(env.unwrapped.config)
    base = r.draw(hist, 1.0)
    assert not np.array_equal(base, r.draw(hist[:39], 1.0))
    # only the follower's attitude of the last state: the body axes move
    x, tgt, ep, ea = hist[-1]
    x_rot = x.copy()
    x_rot[L.Q_R] = [0.5, 0.5, 0.5, 0.5]
    assert not np.array_equal(base, r.draw([*hist[:-1], (x_rot, tgt, ep, ea)], 1.0))
    # only the follower's position of the last state
    x_mov = x.copy()
    x_mov[L.P] += [3.0, -2.0, 1.0]
    assert not np.array_equal(base, r.draw([*hist[:-1], (x_mov, tgt, ep, ea)], 1.0))
    # only the errors shown
    assert not np.array_equal(base, r.draw([*hist[:-1], (x, tgt, ep * 0.5, ea)], 1.0))
    # and back: the same pixels as at first
    assert np.array_equal(base, r.draw(hist, 1.0))
    r.close()


def test_video_loop_of_50_frames(make):
    """What gymnasium's RecordVideo does (without moviepy): render after reset and each step."""
    env = make(render_mode="rgb_array", max_episode_steps=49)
    env.reset(seed=0)
    env.action_space.seed(0)
    frames = [env.render()]
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        frames.append(env.render())
        done = terminated or truncated
    assert len(frames) == 50
    video = np.stack(frames)
    assert video.shape == (50, *SHAPE) and video.dtype == np.uint8
    changed = [not np.array_equal(a, b) for a, b in itertools.pairwise(frames)]
    assert all(changed)


def test_record_video_wrapper(make, tmp_path):
    pytest.importorskip("moviepy")
    import gymnasium as gym

    env = gym.wrappers.RecordVideo(
        make(render_mode="rgb_array", max_episode_steps=20), str(tmp_path),
        episode_trigger=lambda k: True, disable_logger=True,
    )
    env.reset(seed=0)
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    assert list(tmp_path.glob("*.mp4"))


def test_human_mode_shows_frames_and_returns_none(make):
    import matplotlib.pyplot as plt

    assert matplotlib.get_backend().lower() == "agg"
    n_before = len(plt.get_fignums())
    env = make(render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())  # renders in human mode
    assert env.render() is None
    assert len(plt.get_fignums()) == n_before + 1
    env.close()
    assert len(plt.get_fignums()) == n_before


@pytest.mark.parametrize("mode", ["lvlh", "inertial", "rigid"])
def test_desired_axes_match_the_body_axes_at_the_target_attitude(make, mode):
    env, hist = _history(make, 3, leader_attitude=mode)
    x, tgt = hist[-1][0].copy(), hist[-1][1]
    x[L.Q_R] = tgt[3:]
    R = body_axes_in_lvlh(x, mode)
    np.testing.assert_allclose(desired_axes_in_lvlh(x, tgt, mode), R, atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    if mode == "lvlh":
        np.testing.assert_allclose(R, quat_to_dcm(tgt[3:]), atol=1e-12)
    frame = env.render()
    assert frame.shape == SHAPE


def test_clean_title():
    assert clean_title("sac rl_model_200_steps.zip, ep. 3") == "sac rl_model_200_steps, ep. 3"
    assert clean_title("Learning curve: /tmp/pytest-0/test_a0/run") == "Learning curve: run"
    assert clean_title(r"ppo C:\Users\me\runs\final_model.zip") == "ppo final_model"
    assert clean_title("./logs/sac/") == "sac"
    assert clean_title("leader mode 'free', v [m/s]") == "leader mode 'free', v [m/s]"


def test_seed_figures_titles_and_target_lines_in_legends(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    seen = []
    save = Figure.savefig

    def record(fig, *args, **kwargs):
        seen.append(
            (
                fig._suptitle.get_text(),
                [[t.get_text() for t in a.get_legend().get_texts()] for a in fig.axes],
            )
        )
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    t = np.arange(5.0)
    p, v, w = np.ones((5, 3)), np.zeros((5, 3)), np.zeros((5, 3))
    q = np.tile([1.0, 0, 0, 0], (5, 1))
    paths = [tmp_path / "a.png", tmp_path / "b.png"]
    title = f"sac {tmp_path / 'run' / 'rl_model_200_steps.zip'}, episode 0"
    out = seed_figures(t, p, v, q, w, title, paths, [100.0, 70.0, 50.0], [0.0, 1.0, 0.0, 0.0])
    assert out == paths and all(path.stat().st_size > 1000 for path in paths)
    (title3, legends3), (title4, legends4) = seen
    for heading in (title3, title4):
        assert str(tmp_path) not in heading and ".zip" not in heading
        assert heading.endswith("sac rl_model_200_steps, episode 0")
    assert legends3[0] == ["x", "x target", "y", "y target", "z", "z target"]
    assert legends4[0] == ["eta", "eta target", "eps1", "eps1 target", "eps2", "eps2 target",
                           "eps3", "eps3 target"]
    assert "target" not in " ".join(legends3[1] + legends4[1])


@pytest.mark.parametrize("steps", [0, 130])
def test_cached_background_is_a_full_redraw(make, steps):
    """The regions redrawn separately add up to what one full draw gives: nothing drawn
    crosses a region's border (the layout), and no region is stale."""
    from formation_env.render import _rgb_copy

    env, hist = _history(make, steps, seed=0)
    r = FormationRenderer(env.unwrapped.config)
    r.draw(hist[: max(steps // 2, 1)], 1.0)  # other limits first
    r.draw(hist, 1.0)
    canvas = r._fig.canvas
    for region in r._bg:
        canvas.restore_region(region)
    cached = _rgb_copy(np.asarray(canvas.buffer_rgba()))
    canvas.draw()  # every static artist, none of the moving (animated) ones
    assert np.array_equal(cached, _rgb_copy(np.asarray(canvas.buffer_rgba())))
    r.close()
