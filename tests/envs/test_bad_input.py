"""Bad input (issue 11): every bad reset option, state, seed, action or constructor argument gets
a one-line TypeError / ValueError naming the argument, before any compiled code runs; stepping
past termination warns and pays nothing."""

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_env import core
from formation_env.constants import R_EARTH
from formation_env.dynamics import layout as L
from formation_env.envs.formation import Formation6DOFEnv
from formation_env.envs.sb3 import FormationSB3VecEnv
from formation_env.envs.vector import Formation6DOFVectorEnv

# deterministic, fast: a fixed example sequence and no example database
SETTINGS = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TERM_KEYS = ["reward_" + t for t in core.TERM_NAMES]
FIELDS = {sym: (sl, desc) for sl, sym, desc in core.STATE_FIELDS}


def label(sym, name="options['state']"):
    sl, desc = FIELDS[sym]
    return f"{name}[{sl.start}:{sl.stop}] ({desc} {sym})"


def one_line(exc_info):
    msg = str(exc_info.value)
    assert "\n" not in msg, msg
    return msg


@pytest.fixture(scope="module")
def env():
    e = Formation6DOFEnv()
    e.reset(seed=0)
    return e


@pytest.fixture(scope="module")
def x0(env):
    return env.reset(seed=0)[1]["state"].copy()


@pytest.fixture(scope="module")
def venv():
    e = Formation6DOFVectorEnv(num_envs=5)
    e.reset(seed=0)
    return e


def _assert_state_rejected(env, x, sym):
    before = env.state
    with pytest.raises(ValueError) as e:
        env.reset(options={"state": x})
    msg = one_line(e)
    assert label(sym) in msg, msg
    np.testing.assert_array_equal(env.state, before)  # nothing changed
    return msg


# --- states --------------------------------------------------------------------------------
unit_vectors = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)
bad_norms = st.one_of(
    st.just(0.0), st.floats(0.0, 1.0 - 1e-5), st.floats(1.0 + 1e-5, 1e6), st.just(1e300)
)


@SETTINGS
@given(sym=st.sampled_from(["q_r", "q_il"]), direction=unit_vectors, norm=bad_norms)
def test_non_unit_quaternions_are_named(env, x0, sym, direction, norm):
    x = x0.copy()
    d = np.asarray(direction)
    x[FIELDS[sym][0]] = d / np.linalg.norm(d) * norm
    msg = _assert_state_rejected(env, x, sym)
    assert "unit quaternion" in msg and "1e-06" in msg


@SETTINGS
@given(
    direction=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda v: np.linalg.norm(v) > 1e-3
    ),
    radius=st.one_of(
        st.just(0.0), st.floats(0.0, R_EARTH * (1 - 1e-9)), st.floats(1.001e12, 1e300)
    ),
)
def test_leader_inside_the_earth_or_absurdly_far_is_named(env, x0, direction, radius):
    x = x0.copy()
    d = np.asarray(direction)
    x[L.R_L] = d / np.linalg.norm(d) * radius
    msg = _assert_state_rejected(env, x, "r_l")
    assert "R_E = 6378137 m" in msg and "1e+12 m" in msg


@SETTINGS
@given(index=st.integers(0, L.STATE_SIZE - 1), value=st.sampled_from([np.nan, np.inf, -np.inf]))
def test_non_finite_state_entries_are_located(env, x0, index, value):
    x = x0.copy()
    x[index] = value
    with pytest.raises(ValueError) as e:
        env.reset(options={"state": x})
    msg = one_line(e)
    sym = core.STATE_FIELDS[core._FIELD_OF[index]][1]
    assert msg.startswith("options['state'] must be finite") and f"index [{index}]" in msg
    assert f" {sym})" in msg, msg


@SETTINGS
@given(index=st.integers(0, L.STATE_SIZE - 1), value=st.sampled_from([1e300, -1e300, 1e20]))
def test_absurd_state_entries_name_their_field(env, x0, index, value):
    x = x0.copy()
    x[index] = value
    _assert_state_rejected(env, x, core.STATE_FIELDS[core._FIELD_OF[index]][1])


def test_zero_state_and_other_singular_states(env, x0):
    msg = _assert_state_rejected(env, np.zeros(26), "r_l")
    assert "outside the Earth" in msg
    x = x0.copy()
    x[L.V_L] = 0.0
    _assert_state_rejected(env, x, "v_l")
    x[L.V_L] = 3.0 * x0[L.R_L] / np.linalg.norm(x0[L.R_L])  # radial: no LVLH frame
    assert "parallel" in _assert_state_rejected(env, x, "v_l")
    x = x0.copy()
    x[L.P] = [-np.linalg.norm(x0[L.R_L]), 0.0, 0.0]  # the follower at the Earth's centre
    assert "follower outside the Earth" in _assert_state_rejected(env, x, "p")
    for sym, big in (("w_r", 2e4), ("w_l", 2e4), ("v", 2e6), ("p", 2e12)):
        x = x0.copy()
        x[FIELDS[sym][0].start] = big
        _assert_state_rejected(env, x, sym)
    # a bad state is refused before the first step too, for every leader attitude mode
    rigid = Formation6DOFEnv(leader_attitude="rigid")
    x = rigid.reset(seed=0)[1]["state"].copy()
    x[L.Q_L] = 0.0
    _assert_state_rejected(rigid, x, "q_il")


def test_state_shape_and_dtype(env, x0):
    for bad in (np.zeros(25), np.zeros((2, 13)), np.zeros((2, 26)), x0[None, None]):
        with pytest.raises(ValueError, match=r"options\['state'\] must have shape \(26,\)"):
            env.reset(options={"state": bad})
    for bad in (x0 + 0j, x0.astype(str), [*x0[:-1].tolist(), None], "abc"):
        with pytest.raises(ValueError, match=r"options\['state'\] must be a real numeric"):
            env.reset(options={"state": bad})
    # valid forms: (26,), (1, 26), a list; options["state"] = None is no state
    for good in (x0, x0[None], x0.tolist()):
        np.testing.assert_array_equal(env.reset(seed=1, options={"state": good})[1]["state"], x0)
    a = env.reset(seed=1, options={"state": None})[0]
    np.testing.assert_array_equal(a, env.reset(seed=1)[0])


@SETTINGS
@given(rows=st.sets(st.integers(0, 5), min_size=1, max_size=6), sym=st.sampled_from(["q_r", "p"]))
def test_batched_states_report_the_bad_rows(rows, sym):
    p = core.make_params(Formation6DOFEnv().config)
    x = core.initial(np.random.default_rng(0), p, 6).x
    for i in rows:
        if sym == "q_r":
            x[i, L.Q_R] = 0.0
        else:  # the follower at the Earth's centre
            x[i, L.P] = [-np.linalg.norm(x[i, L.R_L]), 0.0, 0.0]
    with pytest.raises(ValueError) as e:
        core.from_physical(x, p)
    msg = one_line(e)
    assert label(sym, "state").replace("[", "[:, ", 1) in msg
    assert msg.endswith(f"in rows {sorted(rows)}"), msg


def test_bad_targets_are_named():
    p = core.make_params(Formation6DOFEnv().config)
    x = core.initial(np.random.default_rng(0), p, 2).x
    t = np.tile([100.0, 70.0, 50.0, 0.0, 1.0, 0.0, 0.0], (2, 1))
    core.from_physical(x, p, t)
    for col, value, field in (
        (4, 0.5, "target quaternion q_d"),
        (0, 1e13, "target position p_d"),
        (5, np.nan, "finite"),
    ):
        bad = t.copy()
        bad[1, col] = value
        with pytest.raises(ValueError, match=re.escape(field)):
            core.from_physical(x, p, bad)
    with pytest.raises(ValueError, match=r"target must have shape \(2, 7\)"):
        core.from_physical(x, p, t[:1])


# --- options -------------------------------------------------------------------------------
not_mappings = st.one_of(
    st.text(max_size=5),
    st.integers(),
    st.floats(allow_nan=False),
    st.lists(st.integers(), max_size=3),
    st.just([("state", None)]),
)


@SETTINGS
@given(options=not_mappings)
def test_options_must_be_a_dict(env, venv, options):
    with pytest.raises(TypeError, match=r"options must be a dict or None.*\['state'\]"):
        env.reset(options=options)
    with pytest.raises(TypeError, match=r"options must be a dict or None.*\['reset_mask'\]"):
        venv.reset(options=options)


@SETTINGS
@given(
    key=st.one_of(st.text(max_size=8), st.integers()).filter(
        lambda k: k not in ("state", "reset_mask")
    )
)
def test_unknown_option_keys_list_the_allowed_ones(env, venv, key):
    with pytest.raises(ValueError, match=r"unknown reset option.*allowed: \['state'\]"):
        env.reset(options={key: 1})
    with pytest.raises(ValueError, match=r"unknown reset option.*allowed: \['reset_mask'\]"):
        venv.reset(options={"reset_mask": None, key: 1})


def test_reset_mask_errors_are_one_line(venv):
    for bad in (np.ones(5, dtype=int), np.ones(512, dtype=np.bool_), [True] * 5, "all"):
        with pytest.raises(ValueError) as e:
            venv.reset(options={"reset_mask": bad})
        assert "options['reset_mask'] must be a bool array of shape (5,)" in one_line(e)


# --- actions -------------------------------------------------------------------------------
def test_action_dtypes(env, venv):
    env.reset(seed=0)
    torch = pytest.importorskip("torch")
    bad_actions = [
        np.zeros(6) + 0.5j,
        np.zeros(6, dtype=np.complex64),
        ["0.5"] * 6,
        np.array(["0.5"] * 6),
        np.array([0.5] * 6, dtype=object),
        [0.5, 0.5, None, 0.5, 0.5, 0.5],
        "0.5",
        {"a": 1},
    ]
    for bad in bad_actions:
        with pytest.raises(ValueError, match=r"action must be a real numeric array") as e:
            env.step(bad)
        one_line(e)
    t = torch.zeros(6, requires_grad=True)
    with pytest.raises(ValueError, match=re.escape("action.detach().cpu().numpy()")):
        env.step(t)
    with pytest.raises(ValueError, match=re.escape("action.detach().cpu().numpy()")):
        venv.step(torch.zeros(5, 6, requires_grad=True))
    with pytest.raises(ValueError, match=r"real numeric.*\(5, 6\)"):
        venv.step(np.zeros((5, 6), dtype=complex))
    # accepted and identical: float32, float64, ints, bools, a list, a CPU tensor without grad
    outs = []
    for good in (
        np.zeros(6, np.float32),
        np.zeros(6),
        np.zeros(6, int),
        np.zeros(6, bool),
        [0] * 6,
        torch.zeros(6),
    ):
        env.reset(seed=3)
        outs.append(env.step(good))
    for o in outs[1:]:
        assert data_equivalence(o, outs[0], exact=True)


@SETTINGS
@given(shape=st.lists(st.integers(0, 7), max_size=3).map(tuple).filter(lambda s: s != (6,)))
def test_action_shapes(env, shape):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(f"action must have shape (6,), got {shape}")):
        env.step(np.zeros(shape))


@SETTINGS
@given(
    cells=st.sets(st.tuples(st.integers(0, 4), st.integers(0, 5)), min_size=1, max_size=8),
    value=st.sampled_from([np.nan, np.inf, -np.inf]),
)
def test_non_finite_action_rows_are_reported(venv, cells, value):
    a = np.zeros((5, 6), dtype=np.float32)
    for i, j in cells:
        a[i, j] = value
    rows = sorted({i for i, _ in cells})
    cols = [sorted(j for i, j in cells if i == r) for r in rows]
    before = venv.state
    with pytest.raises(ValueError) as e:
        venv.step(a)
    msg = one_line(e)
    assert f"action rows {rows} contain NaN/inf (at columns {cols}" in msg, msg
    np.testing.assert_array_equal(venv.state, before)


def test_non_finite_single_and_sb3_actions():
    env = Formation6DOFEnv()
    env.reset(seed=0)
    a = np.zeros(6)
    a[[1, 4]] = np.nan
    with pytest.raises(
        ValueError, match=re.escape("action must be finite, got NaN/inf at index [1, 4]")
    ):
        env.step(a)
    sb3 = FormationSB3VecEnv(3, seed=0, max_episode_steps=10)
    sb3.reset()
    a = np.zeros((3, 6))
    a[2, 0] = np.inf
    with pytest.raises(ValueError, match=re.escape("action rows [2] contain NaN/inf")):
        sb3.step(a)


# --- seeds ---------------------------------------------------------------------------------
bad_seed_types = st.one_of(
    st.floats(allow_nan=True),
    st.text(max_size=4),
    st.booleans(),
    st.just(object()),
    st.just({"a": 1}),
    st.just(b"ab"),
)


@SETTINGS
@given(seed=bad_seed_types)
def test_bad_seed_types(env, venv, seed):
    with pytest.raises(TypeError, match=r"seed must be an int >= 0, a list of num_envs = 5 ints"):
        venv.reset(seed=seed)
    with pytest.raises(TypeError, match=r"seed must be an int >= 0 or None"):
        env.reset(seed=seed)


@SETTINGS
@given(
    seeds=st.lists(st.one_of(st.integers(0, 99), st.none()), min_size=5, max_size=5),
    k=st.integers(0, 4),
    bad=st.one_of(st.floats(), st.text(max_size=2), st.integers(max_value=-1)),
)
def test_bad_seed_entries_are_named(venv, seeds, k, bad):
    seeds[k] = bad
    with pytest.raises((TypeError, ValueError), match=re.escape(f"seed[{k}] must be an int >= 0")):
        venv.reset(seed=seeds)
    with pytest.raises(ValueError, match="num_envs = 5 entries"):
        venv.reset(seed=seeds[:-1])


def test_seeds_of_the_adapters():
    env, venv = Formation6DOFEnv(), Formation6DOFVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match="seed must be an int >= 0"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="seed must be an int >= 0"):
        venv.reset(seed=-1)
    # numpy integers are ints: the same start as the Python int
    np.testing.assert_array_equal(env.reset(seed=np.int64(4))[0], env.reset(seed=4)[0])
    np.testing.assert_array_equal(venv.reset(seed=[np.int64(4), 5])[0], venv.reset(seed=4)[0])
    with pytest.raises(TypeError, match="seed must be an int >= 0 or None"):
        FormationSB3VecEnv(2, seed=1.5)
    sb3 = FormationSB3VecEnv(2)
    with pytest.raises(TypeError, match="seed must be an int >= 0 or None"):
        sb3.seed("1")
    assert sb3.seed(np.int64(3)) == [3, 4]


# --- constructor arguments -----------------------------------------------------------------
@SETTINGS
@given(value=st.one_of(st.text(max_size=3), st.integers(), st.none(), st.floats()))
def test_full_info_must_be_a_bool(value):
    with pytest.raises(TypeError, match=r"full_info must be True or False"):
        FormationSB3VecEnv(2, full_info=value)


@SETTINGS
@given(
    arg=st.sampled_from(["num_envs", "max_episode_steps"]),
    value=st.one_of(st.floats(), st.text(max_size=2), st.booleans(), st.integers(max_value=0)),
)
def test_counts_must_be_positive_ints(arg, value):
    kwargs = {"num_envs": 2, arg: value}
    for cls in (FormationSB3VecEnv, Formation6DOFVectorEnv):
        with pytest.raises((TypeError, ValueError), match=f"{arg} must be an int >= 1") as e:
            cls(**kwargs)
        is_int = isinstance(value, int) and not isinstance(value, bool)
        assert type(e.value) is (ValueError if is_int else TypeError)


def test_valid_constructor_arguments_still_work():
    FormationSB3VecEnv(
        np.int64(2), seed=np.int64(0), max_episode_steps=None, full_info=np.bool_(False)
    )
    Formation6DOFVectorEnv(num_envs=np.int32(2), max_episode_steps=None)


# --- stepping past termination -------------------------------------------------------------
def _collision_env():
    env = Formation6DOFEnv()
    x = env.reset(seed=0)[1]["state"].copy()
    x[L.P], x[L.V], x[L.W_R] = [0.0, -2.6, 0.0], [0.0, 1.0, 0.0], 0.0
    x[L.Q_R] = env.target_q
    env.reset(seed=0, options={"state": x})
    return env


def test_steps_after_termination_warn_once_and_pay_nothing():
    env = _collision_env()
    zero = np.zeros(6, dtype=np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning on the terminating step
        _, r, terminated, _, info = env.step(zero)
    assert terminated and info["termination"] == "collision" and info["reward_terminal"] < -100
    assert r < -100
    for episode in range(2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            after = [env.step(zero) for _ in range(4)]
        messages = [str(w.message) for w in caught]
        assert len(messages) == 1 and "already returned terminated = True" in messages[0]
        for obs, r, terminated, truncated, info in after:
            assert r == 0.0 and terminated and not truncated
            assert all(info[k] == 0.0 for k in TERM_KEYS)
            assert info["termination"] == "collision" and info["is_success"] is False
            assert env.observation_space.contains(obs)
        if episode == 0:  # a new episode warns again once it is stepped past its end
            env = _collision_env()
            assert env.step(zero)[2]
    # a reset episode is unaffected
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, r, terminated, _, info = env.step(zero)
    assert not terminated and r != 0.0 and info["termination"] == ""


def test_steps_after_termination_through_gym_make():
    env = gym.make("Formation6DOF-v0")
    env.reset(seed=0)
    a = np.zeros(6, dtype=np.float32)
    a[5] = 1.0
    for _ in range(100):
        terminated = env.step(a)[2]
        if terminated:
            break
    assert terminated
    with pytest.warns(UserWarning, match="already returned terminated = True"):
        _, r, terminated, _, info = env.step(a)
    assert r == 0.0 and terminated and info["reward_terminal"] == 0.0
    assert info["termination"] == "tumbling"


def test_time_limit_argument_names_the_task_default():
    for cls in (FormationSB3VecEnv, Formation6DOFVectorEnv):
        with pytest.raises(TypeError, match=r"max_episode_steps must be an int >= 1, None or "
                                            r"'task' \(the task's\), got str 'tasks'"):
            cls(2, max_episode_steps="tasks")
        assert cls(2, max_episode_steps="task").max_episode_steps == 2000
    with pytest.raises(ValueError, match=r"task.max_episode_steps must be an integer in "
                                         r"\[1, 1000000000\], got 0"):
        Formation6DOFEnv(task={"max_episode_steps": 0})


def test_steps_after_truncation_warn_once_and_go_on():
    env = Formation6DOFEnv(task={"max_episode_steps": 3, "success_hold_time": 1.0})
    env.reset(seed=0)
    zero = np.zeros(6, dtype=np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the truncating step itself does not warn
        outs = [env.step(zero) for _ in range(3)]
    assert [o[3] for o in outs] == [False, False, True]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        after = [env.step(zero) for _ in range(3)]
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1 and "already returned truncated = True" in messages[0]
    assert all(o[3] for o in after)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not env.step(zero)[3]


def test_reset_state_inside_the_keep_out_sphere_is_refused():
    env = Formation6DOFEnv()
    x = env.reset(seed=0)[1]["state"].copy()
    x[L.P] = [0.5, 0.0, 0.0]
    with pytest.raises(ValueError, match=r"options\['state'\]\[13:16\] \(relative position p\) "
                                         r"must put the follower outside the keep-out sphere"):
        env.reset(options={"state": x})
    x[L.P] = [0.0, 2.0, 0.0]  # on the sphere: allowed (a collision is |p| < the radius)
    env.reset(options={"state": x})
