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
    MAX_HISTORY_POINTS,
    FormationRenderer,
    RenderHistory,
    body_axes_in_lvlh,
    clean_title,
    desired_axes_in_lvlh,
    seed_figures,
)

SHAPE = (480, 960, 3)


def _record(env, info):
    """One render-history record of the env's current step: (state, target, errors)."""
    u = env.unwrapped
    return (u.state, np.r_[u.target_p, u.target_q], info["position_error"],
            info["attitude_error"])


def _history(make, n, seed=0, **kwargs):
    """The env and its render history (a list) after ``n`` steps of seeded random actions."""
    env = make(render_mode="rgb_array", **kwargs)
    _, info = env.reset(seed=seed)
    hist = [_record(env, info)]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))[-1]
        hist.append(_record(env, info))
    return env, hist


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


# --- the bounded history ------------------------------------------------------------------------
def _fake_records(n, seed=0):
    """n records of a random walk: (state, target, position error, attitude error); one state
    array, updated in place (cheap: a RenderHistory copies the position it keeps)."""
    walk = np.cumsum(np.random.default_rng(seed).normal(0, 1, (n, 3)), axis=0)
    x = np.zeros(26)
    x[L.Q_R] = [1.0, 0.0, 0.0, 0.0]
    tgt = np.array([100.0, 70.0, 50.0, 1.0, 0.0, 0.0, 0.0])
    for k in range(n):
        x[L.P] = walk[k]
        yield x, tgt, 100.0 / (1 + k), 50.0 / (1 + k)


def test_render_history_matches_the_list_frames(make):
    """Up to max_points steps a RenderHistory keeps every step: the same frames as the list."""
    env, hist = _history(make, 130, seed=3)
    r = FormationRenderer(env.unwrapped.config)
    bounded = RenderHistory()
    assert np.array_equal(r.draw(bounded, 1.0), r.draw([], 1.0))
    for k, rec in enumerate(hist):
        bounded.append(rec)
        if k in (0, 1, 64, 129, 130):
            assert np.array_equal(r.draw(bounded, 1.0), r.draw(hist[: k + 1], 1.0)), k
    assert len(bounded) == 131 and bounded.stride == 1
    r.close()


def test_render_history_of_the_env_matches_the_list(make):
    """The env recording into a RenderHistory (as formation.py does with one) renders the
    same frames as from the full list."""
    _, hist = _history(make, 40, seed=5)
    env2 = make(render_mode="rgb_array")
    env2.reset(seed=5)
    u = env2.unwrapped
    u._history = RenderHistory()
    u._history.append(hist[0])
    rng = np.random.default_rng(5)
    for _ in range(40):
        env2.step(rng.uniform(-1, 1, 6).astype(np.float32))
    assert len(u._history) == 41
    np.testing.assert_array_equal(u._history.last[0], hist[-1][0])
    assert np.array_equal(env2.render(), FormationRenderer(u.config).draw(hist, 1.0))


def test_render_history_stays_bounded_over_a_long_episode():
    """500 k steps (a plain list: 332 MiB): at most max_points + 1 points, the first and the
    newest step among them, evenly strided, arrays of a fixed size."""
    h = RenderHistory(max_points=64)
    sizes = set()
    for k, rec in enumerate(_fake_records(500_000)):
        h.append(rec)
        if k % 50_000 == 0:
            sizes.add(h.nbytes)
    steps, P, E = h.arrays()
    assert len(h) == 500_000
    assert 32 <= len(steps) <= 65 and len(P) == len(E) == len(steps)
    assert steps[0] == 0 and steps[-1] == 499_999
    assert np.all(np.diff(steps[:-1]) == h.stride) and h.stride == 8192  # 64 x 8192 > 500 k
    assert len(sizes) <= 2 and max(sizes) < 64 * 48 + 100  # fixed once grown
    np.testing.assert_array_equal(P[-1], h.last[0][L.P])
    assert E[-1, 0] == pytest.approx(100.0 / 500_000)


def test_default_bound_keeps_a_2000_step_episode_whole_and_bounds_a_long_one():
    h = RenderHistory()
    positions = []
    for rec in _fake_records(2001):
        h.append(rec)
        positions.append(rec[0][L.P].copy())
    steps, P, _ = h.arrays()
    assert h.stride == 1 and len(steps) == 2001
    np.testing.assert_array_equal(P, positions)
    for rec in _fake_records(3 * MAX_HISTORY_POINTS, seed=1):
        h.append(rec)
    assert len(h.arrays()[0]) <= MAX_HISTORY_POINTS + 1
    assert h.nbytes < 48 * MAX_HISTORY_POINTS + 100  # about 0.5 MB


def test_decimated_history_frame(make):
    """A frame of a decimated history: the time axis spans the whole episode."""
    env, hist = _history(make, 300, seed=1)
    h = RenderHistory(max_points=16)
    for rec in hist:
        h.append(rec)
    assert h.stride > 1
    r = FormationRenderer(env.unwrapped.config)
    frame = r.draw(h, 1.0)
    assert frame.shape == SHAPE and frame.std() > 0
    assert r._err_p.get_xdata()[-1] == 300.0
    r.close()


@pytest.mark.parametrize("bad", [0, 3, 5, -2, 2.0, True, "8"])
def test_render_history_bound_must_be_an_even_int(bad):
    with pytest.raises(ValueError, match="max_points must be an even int >= 4"):
        RenderHistory(max_points=bad)
