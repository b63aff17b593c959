"""FormationGoal6DOF-v0: the goal API, checkers, target distribution, seeding, vector env."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from formation_env import core
from formation_env.config import make_config
from formation_env.envs.goal import (
    GOAL_SIZE,
    REWARD_INPUTS_SIZE,
    FormationGoal6DOFEnv,
    GoalMethods,
    TransitionMemory,
)

from .conftest import mixed_actions

GOAL = "FormationGoal6DOF-v0"


def _rollout(env, seed, actions):
    """(achieved goals, desired goals, infos, rewards, terminated, truncated) of the steps."""
    env.reset(seed=seed)
    out = ([], [], [], [], [], [])
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        for lst, v in zip(out, (obs["achieved_goal"], obs["desired_goal"], info, r, term, trunc)):
            lst.append(v)
        if term or trunc:
            break
    return tuple(np.array(v) for v in out)


def test_checkers_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(GOAL).unwrapped)
        # SB3's checker calls env.compute_reward: gym.make's outermost wrapper (GoalMethods)
        # has it, though Gymnasium 1.x wrappers forward no attributes
        sb3_check_env(gym.make(GOAL))
        sb3_check_env(GoalMethods(gym.make(GOAL, max_episode_steps=50)))
        sb3_check_env(gym.make(GOAL).unwrapped)
        check_env(gym.make(GOAL, observation={"time_to_go": True}).unwrapped,
                  skip_render_check=True)


def test_spaces_and_the_default_task_otherwise():
    env = gym.make(GOAL)
    space = env.observation_space
    assert set(space) == {"observation", "achieved_goal", "desired_goal"}
    assert space["observation"].shape == (14,)
    assert space["achieved_goal"].shape == space["desired_goal"].shape == (GOAL_SIZE,)
    cfg = env.unwrapped.config
    assert cfg.task.randomize_target and cfg.task.target_distribution == "shell"
    base = make_config()
    assert cfg.scenario == base.scenario and cfg.reward == base.reward
    assert base.task.target_distribution == "box"  # Formation6DOF-v0 unchanged
    assert env.spec.max_episode_steps == 2000


@pytest.mark.parametrize("kwargs", [{}, {"actuators": {"action_exponent": 3.0}},
                                    {"reward": {"progress_weight": 0.5, "hold_bonus": 1.0,
                                                "fuel_weight": 10.0},
                                     "task": {"arrival_time": 20.0, "success_hold_time": 10.0}}])
def test_compute_reward_equals_the_step_reward_for_every_batch_shape(kwargs):
    env = gym.make(GOAL, task={"max_episode_steps": 120, **kwargs.get("task", {})},
                   **{k: v for k, v in kwargs.items() if k != "task"})
    actions = mixed_actions(np.random.default_rng(0), 1, 120, tumble=())[:, 0]
    actions[60:, 5] = 1.0  # tumbles before the time limit: the terminal term too
    ag, dg, infos, rewards, term, _ = _rollout(env, 3, actions)
    assert term[-1] and infos[-1]["reward_terminal"] < 0.0
    u = env.unwrapped
    for k in range(len(rewards)):  # shape (): one info dict
        assert u.compute_reward(ag[k], dg[k], infos[k]) == rewards[k]
    assert np.array_equal(u.compute_reward(ag, dg, infos), rewards)  # (n,)
    m = len(rewards) // 2 * 2
    got = u.compute_reward(ag[:m].reshape(2, -1, 7), dg[:m].reshape(2, -1, 7),
                           infos[:m].reshape(2, -1))  # (n, m)
    assert got.shape == (2, m // 2) and np.array_equal(got.ravel(), rewards[:m])
    batched = {"reward_inputs": np.stack([i["reward_inputs"] for i in infos])}
    assert np.array_equal(u.compute_reward(ag, dg, batched), rewards)
    assert u.compute_terminated(ag[-1], dg[-1], infos[-1])
    assert not u.compute_terminated(ag[0], dg[0], infos[0])
    assert not u.compute_truncated(ag, dg, infos).any()


def test_relabelled_reward_is_the_reward_of_that_goal():
    """compute_reward with another goal is what the core pays for that goal on the same
    transition (the property HER relies on)."""
    env = gym.make(GOAL, actuators={"action_exponent": 3.0})
    u = env.unwrapped
    env.reset(seed=7)
    rng = np.random.default_rng(1)
    p = u.adapter_spec.core_params
    for _ in range(40):
        plant, t = u.plant, u._steps
        a = rng.uniform(-1, 1, 6)
        obs, _, _, _, info = env.step(a)
        goals = np.concatenate([rng.uniform(-150, 150, (5, 3)), rng.normal(size=(5, 4))], 1)
        goals[:, 3:] /= np.linalg.norm(goals[:, 3:], axis=1, keepdims=True)
        goals[0] = obs["achieved_goal"]  # reached: the kernels pay their most
        got = u.compute_reward(obs["achieved_goal"], goals, info)
        st = core.State(np.repeat(plant.state, 5, 0), goals, np.zeros(5, dtype=np.int64),
                        np.zeros(5), np.full(5, t))
        want = core.step(st, np.repeat(a[None], 5, 0), p.__class__(*p)).reward
        assert np.array_equal(got, want)


def test_truncation_and_reset_info():
    env = gym.make(GOAL, task={"max_episode_steps": 5})
    obs, info = env.reset(seed=0)
    assert info["reward_inputs"].shape == (REWARD_INPUTS_SIZE,)
    reset_reward = sum(v for k, v in info.items()
                       if k.startswith("reward_") and k != "reward_inputs")
    assert env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == \
        pytest.approx(reset_reward, abs=1e-12)
    for _ in range(5):
        obs, _, term, trunc, info = env.step(np.zeros(6))
    assert trunc and not term
    assert env.unwrapped.compute_truncated(obs["achieved_goal"], obs["desired_goal"], info)


def test_targets_in_the_shell_and_uniform_attitude():
    p = core.make_params(make_config(task={"randomize_target": True,
                                           "target_distribution": "shell"}))
    st = core.initial(np.random.default_rng(0), p, 40_000)
    r = np.linalg.norm(st.target[:, :3], axis=1)
    assert r.min() >= 20.0 and r.max() <= 200.0
    # uniform in the volume: r^3 uniform between 20^3 and 200^3 (standard errors at n = 40 000:
    # 0.0014 for the mean, 0.0022 for the quartile fraction; the bounds are 7 of them)
    frac = (r ** 3 - 20.0 ** 3) / (200.0 ** 3 - 20.0 ** 3)
    assert abs(np.mean(frac) - 0.5) < 0.01 and abs(np.mean(frac < 0.25) - 0.25) < 0.015
    q = st.target[:, 3:]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # uniform on SO(3) = uniform on S^3: E|q_i| = 4 / (3 pi) for every component (std of |q_i|
    # sqrt(1/4 - (4 / (3 pi))^2) = 0.26, standard error 0.0013: the bound is 6 of them)
    assert np.allclose(np.mean(np.abs(q), axis=0), 4.0 / (3.0 * np.pi), rtol=0, atol=0.008)
    # through the env: the goal is the target, eta >= 0, outside the keep-out radius
    env = gym.make(GOAL, task={"target_radius_range": [30.0, 40.0]})
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        g = obs["desired_goal"]
        assert 30.0 <= np.linalg.norm(g[:3]) <= 40.0 and g[3] >= 0.0
        assert np.array_equal(g[:3], env.unwrapped.plant.target_p[0])


@pytest.mark.parametrize("task, match", [
    ({"target_radius_range": [1.0, 100.0]}, "keep_out_radius"),
    ({"target_radius_range": [100.0, 50.0]}, "inner <= outer"),
    ({"target_radius_range": [20.0, 990.0]}, "escape_radius"),
    ({"target_distribution": "ring"}, "target_distribution"),
])
def test_bad_target_distribution(task, match):
    with pytest.raises(ValueError, match=match):
        gym.make(GOAL, task=task)


def test_same_seed_same_trajectory():
    actions = mixed_actions(np.random.default_rng(2), 1, 200, tumble=())[:, 0]
    a = _rollout(gym.make(GOAL), 11, actions)
    b = _rollout(gym.make(GOAL), 11, actions)
    c = _rollout(gym.make(GOAL), 12, actions)
    for x, y in zip(a[:2] + a[3:], b[:2] + b[3:]):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[1], c[1])


def test_bad_input_same_errors_as_the_single_env():
    goal, base = gym.make(GOAL), gym.make("Formation6DOF-v0")
    for env in (goal, base):
        env.reset(seed=0)
    for bad in (np.full(6, np.nan), np.zeros(5), ["a"] * 6, np.zeros(6, dtype=complex)):
        errors = []
        for env in (goal, base):
            with pytest.raises(ValueError) as err:
                env.step(bad)
            errors.append(str(err.value))
        assert errors[0] == errors[1]
    for kwargs in ({"seed": -1}, {"seed": 1.5}, {"options": {"nope": 1}}):
        errors = []
        for env in (goal, base):
            with pytest.raises((TypeError, ValueError)) as err:
                env.reset(**kwargs)
            errors.append((type(err.value), str(err.value)))
        assert errors[0] == errors[1]
    u = goal.unwrapped
    obs, info = goal.reset(seed=0)
    with pytest.raises(ValueError, match="achieved_goal must have shape"):
        u.compute_reward(np.zeros(6), obs["desired_goal"], info)
    with pytest.raises(ValueError, match="reward_inputs"):
        u.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})
    with pytest.raises(ValueError, match="broadcast"):
        u.compute_reward(np.tile(obs["achieved_goal"], (3, 1)),
                         np.tile(obs["desired_goal"], (2, 1)), info)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_equals_single_envs(mode):
    n, steps = 3, 90
    kwargs = {"task": {"max_episode_steps": 40}}
    venv = gym.make_vec(GOAL, n, vectorization_mode="vector_entry_point", autoreset_mode=mode,
                        **kwargs)
    assert type(venv.unwrapped).__name__ == "FormationGoal6DOFVectorEnv"
    envs = [gym.make(GOAL, **kwargs) for _ in range(n)]
    obs, info = venv.reset(seed=5)
    singles = [e.reset(seed=5 + i) for i, e in enumerate(envs)]
    for key in obs:
        assert np.array_equal(obs[key], np.stack([o[key] for o, _ in singles]))
    assert np.array_equal(info["reward_inputs"],
                          np.stack([i["reward_inputs"] for _, i in singles]))
    actions = mixed_actions(np.random.default_rng(4), n, steps, tumble=(1,))
    done = np.zeros(n, dtype=bool)
    for a in actions:
        obs, r, term, trunc, info = venv.step(a)
        for i, env in enumerate(envs):
            if mode == AutoresetMode.NEXT_STEP and done[i]:
                o, _ = env.reset()
                ri = None
            else:
                o, ri, te, tr, inf = env.step(a[i])
                assert (te, tr) == (term[i], trunc[i])
                assert r[i] == ri
                final = mode == AutoresetMode.SAME_STEP and (te or tr)
                src = info["final_info"] if final else info
                assert np.array_equal(src["reward_inputs"][i], inf["reward_inputs"])
                if final:
                    fo = info["final_obs"][i]
                    assert all(np.array_equal(fo[k], o[k]) for k in o)
                    assert venv.unwrapped.compute_reward(
                        fo["achieved_goal"], fo["desired_goal"],
                        {"reward_inputs": src["reward_inputs"][i]}) == ri
                    o, _ = env.reset()
            for key in o:
                assert np.array_equal(obs[key][i], o[key])
        live = info["reward_inputs"][:, 35] >= 0  # rows that are a step (not a reset)
        got = venv.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert np.array_equal(got[live], r[live])
        done = term | trunc


def test_pickle_and_class():
    import pickle

    env = FormationGoal6DOFEnv()
    env.reset(seed=3)
    clone = pickle.loads(pickle.dumps(env))
    a = np.full(6, 0.1)
    o1, r1, *_ = env.step(a)
    o2, r2, *_ = clone.step(a)
    assert r1 == r2 and all(np.array_equal(o1[k], o2[k]) for k in o1)


def test_registration_in_a_fresh_interpreter():
    import subprocess
    import sys

    code = ("import gymnasium as gym\n"
            "env = gym.make('formation_env:FormationGoal6DOF-v0')\n"
            "assert env.spec.max_episode_steps == 2000\n"
            "print(env.spec.entry_point, env.spec.vector_entry_point)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["formation_env.envs.goal:FormationGoal6DOFEnv",
                                  "formation_env.envs.goal:FormationGoal6DOFVectorEnv"]


def _goal_sb3_pair(n, seed, **kwargs):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from formation_env.envs.sb3 import FormationGoalSB3VecEnv

    ours = FormationGoalSB3VecEnv(n, seed=seed, **kwargs)
    ref = DummyVecEnv([lambda: gym.make(GOAL, **kwargs)] * n)
    ref.seed(seed)
    return ours, ref


def _dicts(x):
    """x with every mapping a plain dict (DummyVecEnv's observations are OrderedDicts)."""
    if isinstance(x, dict):
        return {k: _dicts(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return type(x)(_dicts(v) for v in x)
    return x


def _no_episode(infos):
    """The infos without ``episode`` (the batched VecEnv adds Monitor's; DummyVecEnv has none)."""
    return [{k: v for k, v in info.items() if k != "episode"} for info in infos]


@pytest.mark.parametrize("full_info", [True, False])
def test_sb3_goal_vecenv_equals_dummy_vec_env_of_single_envs(full_info):
    """FormationGoalSB3VecEnv: row i equals DummyVecEnv's env i bit for bit -- the Dict
    observations, rewards, dones, the reward inputs and every other info key, the terminal
    observations (dicts), the reset infos -- over time limits and terminations."""
    from gymnasium.utils.env_checker import data_equivalence

    n = 4
    kwargs = {"task": {"max_episode_steps": 40}, "actuators": {"action_exponent": 3.0}}
    ours, ref = _goal_sb3_pair(n, 5, **kwargs)
    if not full_info:
        ours.full_info = False
    same = lambda a, b: data_equivalence(_dicts(a), _dicts(b), exact=True)  # noqa: E731
    assert same(ours.reset(), ref.reset())
    keys = None if full_info else ("reward_inputs", "TimeLimit.truncated", "terminal_observation",
                                   "is_success", "termination", "position_error",
                                   "attitude_error", "delta_v")
    pick = lambda infos: [{k: v for k, v in i.items() if keys is None or k in keys}  # noqa: E731
                          for i in _no_episode(infos)]
    assert same(pick(ours.reset_infos), pick(ref.reset_infos))
    actions = mixed_actions(np.random.default_rng(1), n, 130)
    ends = terminations = 0
    for t in range(130):
        o1, r1, d1, i1 = ours.step(actions[t])
        o2, r2, d2, i2 = ref.step(actions[t])
        assert same((o1, r1, d1), (o2, r2, d2)), t
        assert same(pick(i1), pick(i2)), t
        assert same(pick(ours.reset_infos), pick(ref.reset_infos)), t
        ends += int(d1.sum())
        terminations += sum(bool(d and not i["TimeLimit.truncated"]) for d, i in zip(d1, i1))
    assert ends >= 9 and terminations >= 1  # time limits and env 1's tumbling


def test_sb3_goal_vecenv_compute_reward_is_the_step_reward():
    """``env_method("compute_reward", ...)`` (what HER calls) gives the env's reward; other
    methods are refused."""
    ours, _ = _goal_sb3_pair(3, 0, task={"max_episode_steps": 20})
    ours.reset()
    actions = mixed_actions(np.random.default_rng(0), 3, 25)
    for t in range(25):
        obs, rewards, dones, infos = ours.step(actions[t])
        (got,) = ours.env_method("compute_reward", obs["achieved_goal"], obs["desired_goal"],
                                 infos, indices=[0])
        keep = ~dones  # an ended row's obs is the next episode's start
        assert np.array_equal(got.astype(np.float32)[keep], rewards[keep])
    assert len(ours.env_method("compute_truncated", obs["achieved_goal"], obs["desired_goal"],
                               infos)) == 3
    with pytest.raises(NotImplementedError, match="per-env objects"):
        ours.env_method("render")


# --- the goal methods on what gym.make returns; the transition memory; malformed goals ----------
def test_gym_make_exposes_the_goal_methods_and_recreates_from_its_spec():
    env = gym.make(GOAL)
    assert type(env) is FormationGoal6DOFEnv  # no wrapper hides compute_reward
    # (gym.make(env.spec) adds TimeLimit(2000): env.spec carries the env's own time limit)
    wrapped = GoalMethods(gym.make(GOAL, max_episode_steps=100))
    for e in (env, wrapped):
        obs, _ = e.reset(seed=3)
        obs, r, _, _, info = e.step(np.full(6, 0.3))
        args = (obs["achieved_goal"], obs["desired_goal"], info)
        u = e.unwrapped
        assert e.compute_reward(*args) == u.compute_reward(*args) == r
        assert e.get_wrapper_attr("compute_reward")(*args) == r
        assert e.compute_terminated(*args) == u.compute_terminated(*args)
        assert e.compute_truncated(*args) == u.compute_truncated(*args)
    with pytest.raises(RuntimeError, match="reset"):  # the env's own order check
        gym.make(GOAL).step(np.zeros(6))


def test_reward_without_infos_from_the_transition_memory():
    """SB3's HerReplayBuffer(copy_info_dict=False) passes empty dicts: the reward inputs come
    from TRANSITIONS (keyed by the achieved goal); equal to the reward with the infos for the
    real and for relabelled goals, single and vector env."""
    actions = mixed_actions(np.random.default_rng(5), 1, 60, tumble=())[:, 0]
    ag, dg, infos, rewards, term, _ = _rollout(gym.make(GOAL, task={"max_episode_steps": 60}), 8,
                                                actions)
    env = gym.make(GOAL)
    empty = [{} for _ in range(len(ag))]
    np.testing.assert_array_equal(env.compute_reward(ag, dg, empty), rewards)
    np.testing.assert_array_equal(env.compute_reward(ag, dg, None), rewards)
    np.testing.assert_array_equal(env.compute_terminated(ag, dg, empty), term)
    relabelled = ag[::-1]
    np.testing.assert_array_equal(env.compute_reward(ag, relabelled, empty),
                                  env.compute_reward(ag, relabelled, infos))
    assert env.compute_reward(ag[3], dg[3], {}) == rewards[3]
    venv = gym.make_vec(GOAL, 2, vectorization_mode="vector_entry_point",
                        task={"max_episode_steps": 30})
    venv.reset(seed=1)
    for _ in range(40):
        obs, r, *_, info = venv.step(venv.action_space.sample())
        stepped = info["reward_inputs"][:, 35] >= 0  # (not the rows reset by autoreset)
        np.testing.assert_array_equal(
            venv.compute_reward(obs["achieved_goal"][stepped], obs["desired_goal"][stepped],
                                [{}] * stepped.sum()), r[stepped])


def test_transition_memory_bounds_and_errors():
    mem = TransitionMemory(3)
    goals = np.tile(np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], (5, 1))
    goals[:, 0] = np.arange(5) * 10.0 + 5.0
    rows = np.arange(5)[:, None] * np.ones(REWARD_INPUTS_SIZE)
    mem.record(goals, rows)
    assert len(mem) == 3
    np.testing.assert_array_equal(mem.lookup(goals[2:]), rows[2:])
    with pytest.raises(ValueError, match=r"achieved_goal rows \[0, 1\] \(of 5\).*"
                                         "copy_info_dict=True"):
        mem.lookup(goals)
    mem = TransitionMemory(10)
    mem._CHUNK = 4  # chunks of 4, 4 and 2 rows: the ring wraps across them
    many = np.tile(goals[:1], (23, 1))
    many[:, 1] = np.arange(23.0)
    values = np.arange(23.0)[:, None] * np.ones(REWARD_INPUTS_SIZE)
    for lo, hi in ((0, 3), (3, 9), (9, 9), (9, 23)):
        mem.record(many[lo:hi], values[lo:hi])
    assert len(mem) == 10 and [len(c) for c in mem._chunks] == [4, 4, 2]
    np.testing.assert_array_equal(mem.lookup(many[13:][::-1]), values[13:][::-1])
    with pytest.raises(ValueError, match=r"rows \[0\]"):
        mem.lookup(many[12:14])
    mem.record(many, values)  # more rows than the capacity: the last 10 stay
    np.testing.assert_array_equal(mem.lookup(many[13:]), values[13:])
    mem.resize(0)
    mem.record(goals, rows)
    assert len(mem) == 0
    with pytest.raises(ValueError, match="capacity must be an int >= 0"):
        TransitionMemory(-1)
    env = gym.make(GOAL)
    obs, _ = env.reset(seed=0)  # a reset is no transition: nothing to look up
    with pytest.raises(ValueError, match="no 'reward_inputs'"):
        env.compute_reward(obs["achieved_goal"], obs["desired_goal"], [{}])


def _one_step():
    env = gym.make(GOAL)
    env.reset(seed=0)
    obs, _, _, _, info = env.step(np.full(6, 0.1))
    return env, obs["achieved_goal"], obs["desired_goal"], info


def _replaced(goal, index, value):
    g = np.array(goal, dtype=np.float64)
    g[index] = value
    return g


@pytest.mark.parametrize("which", ["achieved_goal", "desired_goal"])
@pytest.mark.parametrize("make_bad, match", [
    (lambda g: np.zeros(7), r"\[\.\.\., 3:7\] \(attitude quaternion q\) must be a unit "
                            r"quaternion.*got norm \[0\] in rows \[0\]"),
    (lambda g: np.full(7, 1e300), r"\[\.\.\., 0:3\] \(position p\) must have norm <= 1e\+12 m, "
                                  r"got norm \[1\.73205e\+300\]"),
    (lambda g: _replaced(g, 3, 1e300), r"3:7\] \(attitude quaternion q\) must be a unit"),
    (lambda g: np.full(7, np.nan), r"must be finite, got NaN/inf at index \[0, 1, 2, 3, 4, 5, 6\]"),
    (lambda g: _replaced(g, 1, np.inf), r"must be finite, got NaN/inf at index \[1\]"),
    (lambda g: _replaced(g, 4, 0.5), r"must be a unit quaternion, scalar first \(\| \|q\| - 1 \| "
                                     r"<= 1e-06\)"),
    (lambda g: np.tile(g, (2, 1)) * np.array([[1.0], [0.0]]), r"in rows \[1\] \(of its 2 goal"),
    (lambda g: g[:6], r"must have shape \(\.\.\., 7\) \(p \[m\], q\), got \(6,\)"),
    (lambda g: g.astype(complex), "must be a real numeric array"),
])
def test_malformed_goals_one_line_value_errors(which, make_bad, match):
    env, ag, dg, info = _one_step()
    goals = {"achieved_goal": ag, "desired_goal": dg}
    goals[which] = make_bad(goals[which])
    for method in (env.compute_reward, env.compute_terminated, env.compute_truncated):
        with pytest.raises(ValueError, match=match) as err:
            method(goals["achieved_goal"], goals["desired_goal"], info)
        msg = str(err.value)
        assert msg.startswith(which) and "\n" not in msg


@pytest.mark.parametrize("column, value, match", [
    (slice(None), 0.0, r"info\['reward_inputs'\]\[:, 0:3\] \(leader position r_l\) must have "
                       r"norm in \[R_E"),
    (30, np.nan, r"info\['reward_inputs'\] must be finite, got NaN/inf at index \[30\] "
                 r"\(action\)"),
    (2, np.inf, r"at index \[2\] \(state\)"),
    (35, 0.5, r"\[\.\.\., 35\] \(t, steps since the reset before the step\) must be an "
              r"integer >= -1"),
    (35, -2.0, "must be an integer >= -1"),
    (36, 0.5, r"\[\.\.\., 36\] \(nonfinite flag\) must be 0 or 1"),
    (26, 1e300, r"\[\.\.\., 26:29\] \(position_before, p before the step\) must have norm"),
    (10, 1e5, r"info\['reward_inputs'\]\[:, 10:13\] .* must have norm <= 10000 rad/s"),
])
def test_malformed_reward_inputs_one_line_value_errors(column, value, match):
    env, ag, dg, info = _one_step()
    ri = np.array(info["reward_inputs"])
    ri[column] = value
    for method in (env.compute_reward, env.compute_terminated):
        with pytest.raises(ValueError, match=match) as err:
            method(ag, dg, {"reward_inputs": ri})
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 37\), got \(36,\)"):
        env.compute_reward(ag, dg, {"reward_inputs": ri[:36]})
    with pytest.raises(ValueError, match="items without 'reward_inputs'"):
        env.compute_reward(np.tile(ag, (2, 1)), dg, [info, {}])
