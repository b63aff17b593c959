"""The vector adapters equal N single envs with seeds seed + i, bit for bit."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from formation_env import core
from formation_env.dynamics import kernel
from formation_env.envs.sb3 import FormationSB3VecEnv
from formation_env.envs.vector import Formation6DOFVectorEnv

from .conftest import TUMBLE_AFTER, mixed_actions

N, STEPS, LIMIT = 4, 110, TUMBLE_AFTER + 10  # env 1 tumbles, the others are truncated


def _pair(mode, **kwargs):
    ours = gym.make_vec("Formation6DOF-v0", num_envs=N, vectorization_mode="vector_entry_point",
                        max_episode_steps=LIMIT, autoreset_mode=mode, **kwargs)
    ref = gym.make_vec("Formation6DOF-v0", num_envs=N, vectorization_mode="sync",
                       max_episode_steps=LIMIT, vector_kwargs={"autoreset_mode": mode}, **kwargs)
    return ours, ref


_ZOO_KEYS = ("TimeLimit.truncated", "_TimeLimit.truncated")


def _plain(out):
    """``out`` without the info key that rl_zoo3's patched TimeLimit adds at the limit (when
    tests/agents/test_zoo.py has imported rl_zoo3 into this process): the env truncates itself
    and adds no such key, so only the TimeLimit-wrapped reference would have it."""
    if isinstance(out, tuple):
        return tuple(_plain(v) for v in out)
    if isinstance(out, dict):
        return {k: _plain(v) for k, v in out.items() if k not in _ZOO_KEYS}
    return out


def _same(a, b, what):
    assert data_equivalence(_plain(a), _plain(b), exact=True), what


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_vector_env_equals_sync_vector_env_of_single_envs(mode):
    ours, ref = _pair(mode)
    assert isinstance(ours.unwrapped, Formation6DOFVectorEnv)
    assert ours.metadata["autoreset_mode"] == mode
    _same(ours.reset(seed=42), ref.reset(seed=42), "reset")
    actions = mixed_actions(np.random.default_rng(0), N, STEPS)
    ends = 0
    for t in range(STEPS):
        out_o, out_r = ours.step(actions[t]), ref.step(actions[t])
        _same(out_o, out_r, f"step {t}")
        done = out_o[2] | out_o[3]
        ends += int(done.sum())
        if mode == AutoresetMode.DISABLED and done.any():
            opts = {"reset_mask": done}
            _same(ours.reset(options=opts), ref.reset(options=dict(opts)), f"masked reset {t}")
    assert ends >= 6  # tumbles and truncations both happened
    ours.close()
    ref.close()


def test_vector_env_randomised_target_body_force():
    ours, ref = _pair(AutoresetMode.NEXT_STEP, task={"randomize_target": True},
                      actuators={"force_frame": "body"})
    _same(ours.reset(seed=[5, 9, 1, 3]), ref.reset(seed=[5, 9, 1, 3]), "reset")
    actions = mixed_actions(np.random.default_rng(1), N, 50)
    for t in range(50):
        _same(ours.step(actions[t]), ref.step(actions[t]), f"step {t}")


def test_next_step_autoreset_semantics():
    env = Formation6DOFVectorEnv(num_envs=3, max_episode_steps=5)
    obs0, _ = env.reset(seed=0)
    a = np.zeros((3, 6), dtype=np.float32)
    for _ in range(4):
        _, _, term, trunc, _ = env.step(a)
        assert not (term | trunc).any()
    _, _, term, trunc, _ = env.step(a)
    assert trunc.all() and not term.any()
    assert list(env.steps) == [5, 5, 5]
    obs, reward, term, trunc, info = env.step(np.full((3, 6), np.float32(0.7)))
    assert not (term | trunc).any() and np.all(reward == 0.0)
    assert list(env.steps) == [0, 0, 0]
    assert np.all(info["reward_ctrl"] == 0.0)  # the reset info, not a step's
    # the start states come from the continued generators, not the first ones
    assert not np.array_equal(obs, obs0)


def test_one_kernel_call_per_step(monkeypatch):
    # one compiled call advances and evaluates every env (core.advance: action map, RK4 and
    # evaluation fused; the bare RK4 kernel is not called separately)
    env = Formation6DOFVectorEnv(num_envs=64)
    env.reset(seed=0)
    calls = []
    real = core.advance

    def counting(X0, *args):
        calls.append(X0.shape[0])
        return real(X0, *args)

    def no_bare_kernel(*args):
        raise AssertionError("core.step called the bare RK4 kernel")

    monkeypatch.setattr(core, "advance", counting)
    monkeypatch.setattr(kernel, "rk4_batch", no_bare_kernel)
    for _ in range(3):
        env.step(env.action_space.sample())
    assert calls == [64, 64, 64]


def test_vector_env_bad_input():
    env = Formation6DOFVectorEnv(num_envs=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 6), dtype=np.float32))
    bad = np.zeros((2, 6), dtype=np.float32)
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    with pytest.raises(ValueError, match="autoreset_mode"):
        Formation6DOFVectorEnv(num_envs=2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs"):
        Formation6DOFVectorEnv(num_envs=0)
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": np.array([1, 0])})


def _sb3_pair(seed):
    ours = FormationSB3VecEnv(N, seed=seed, max_episode_steps=LIMIT)
    ref = DummyVecEnv([lambda: Monitor(gym.make("Formation6DOF-v0", max_episode_steps=LIMIT))]
                      * N)
    ref.seed(seed)
    return ours, ref


def _strip_time(infos):
    out = []
    for info in infos:
        info = dict(info)
        if "episode" in info:
            info["episode"] = {k: v for k, v in info["episode"].items() if k != "t"}
        out.append(info)
    return out


def test_sb3_vecenv_equals_dummy_vec_env_of_monitored_single_envs():
    ours, ref = _sb3_pair(13)
    _same(ours.reset(), ref.reset(), "reset")
    _same(ours.reset_infos, ref.reset_infos, "reset infos")
    actions = mixed_actions(np.random.default_rng(2), N, STEPS)
    episodes = 0
    for t in range(STEPS):
        o1, r1, d1, i1 = ours.step(actions[t])
        o2, r2, d2, i2 = ref.step(actions[t])
        _same((o1, r1, d1), (o2, r2, d2), f"step {t}")
        _same(_strip_time(i1), _strip_time(i2), f"infos {t}")
        episodes += sum("episode" in i for i in i1)
    assert episodes >= 6
    _same(ours.reset_infos, ref.reset_infos, "reset infos at the end")
    assert any(i.get("TimeLimit.truncated") for i in i1) or episodes


def test_sb3_vecenv_terminal_observation_and_truncation_flag():
    env = FormationSB3VecEnv(2, seed=0, max_episode_steps=LIMIT)
    env.reset()
    actions = mixed_actions(np.random.default_rng(0), 2, LIMIT, tumble=(0,))
    for t in range(LIMIT):
        obs, _, dones, infos = env.step(actions[t])
        if dones[0] and "terminal_observation" in infos[0] and t < LIMIT - 1:
            assert infos[0]["termination"] == "tumbling"
            assert infos[0]["TimeLimit.truncated"] is False
            assert not np.array_equal(obs[0], infos[0]["terminal_observation"])
    assert dones[1] and infos[1]["TimeLimit.truncated"] is True
    assert infos[1]["episode"]["l"] == LIMIT


def test_sb3_algorithm_runs_on_it():
    from stable_baselines3 import PPO

    venv = FormationSB3VecEnv(4, seed=0, full_info=False)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert venv.get_attr("state", [0])[0].shape == (26,)
    assert venv.env_is_wrapped(Monitor) == [False] * 4


def _truncation_steps(step, n_steps):
    """The 1-based steps at which ``step()`` reports truncation (for env 0 of a vector env)."""
    out = []
    for t in range(1, n_steps + 1):
        truncated = np.asarray(step()[3]).reshape(-1)[0]
        if truncated:
            out.append(t)
    return out


def test_time_limit_is_the_tasks_in_every_adapter():
    task = {"max_episode_steps": 7}
    zero = np.zeros(6, dtype=np.float32)
    env = gym.make("Formation6DOF-v0", task=task)
    assert env.spec.max_episode_steps == 7
    env.reset(seed=0)
    assert _truncation_steps(lambda: env.step(zero), 9) == [7, 8, 9]  # as TimeLimit does
    vec = gym.make_vec("Formation6DOF-v0", num_envs=2, vectorization_mode="vector_entry_point",
                       task=task)
    vec.reset(seed=0)
    assert vec.unwrapped.max_episode_steps == 7
    assert _truncation_steps(lambda: vec.step(np.zeros((2, 6))), 9) == [7]  # then auto-reset
    sb3 = FormationSB3VecEnv(2, seed=0, task=task)
    sb3.reset()
    ends = [t for t in range(1, 16) if sb3.step(np.zeros((2, 6)))[3][0]["TimeLimit.truncated"]]
    assert ends == [7, 14]
    # an explicit limit of the vector adapters overrides the task's; gym.make's shortens it
    assert Formation6DOFVectorEnv(2, max_episode_steps=5, task=task).max_episode_steps == 5
    assert FormationSB3VecEnv(2, max_episode_steps=None, task=task).max_episode_steps is None
    short = gym.make("Formation6DOF-v0", task=task, max_episode_steps=4)
    short.reset(seed=0)
    assert short.spec.max_episode_steps == 4
    assert _truncation_steps(lambda: short.step(zero), 5)[:1] == [4]


def test_default_truncation_at_step_2000_as_the_registered_time_limit_did():
    """The env truncates itself at 2000 steps, exactly as the TimeLimit wrapper of the former
    registration did (same outputs at every step), with no TimeLimit in its wrappers."""
    ours = gym.make("Formation6DOF-v0")
    ref = gym.make("Formation6DOF-v0", max_episode_steps=2000)  # the former registration's
    assert "TimeLimit" not in str(ours) and "TimeLimit" in str(ref)
    assert ours.spec.max_episode_steps == 2000
    assert gym.spec("Formation6DOF-v0").max_episode_steps is None  # the env's own limit
    _same(ours.reset(seed=4), ref.reset(seed=4), "reset")
    a = np.full(6, 0.01, dtype=np.float32)
    for t in range(1, 2001):
        out = ours.step(a)
        _same(out, ref.step(a), f"step {t}")
        assert out[3] == (t == 2000)


def test_vector_adapters_build_no_single_env(monkeypatch):
    from formation_env.envs.formation import Formation6DOFEnv

    def refuse(*args, **kwargs):
        raise AssertionError("an adapter built a single env")

    monkeypatch.setattr(Formation6DOFEnv, "__init__", refuse)
    vec = Formation6DOFVectorEnv(3)
    sb3 = FormationSB3VecEnv(3)
    assert vec.single_observation_space == sb3.observation_space
    assert vec.single_action_space == sb3.action_space


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_start_states_drawn_ahead_change_nothing(mode):
    """More auto-resets than batch.DRAW_AHEAD per env, then a full reset that keeps the
    generators, then a reseed of one env: still the sync vector env of single envs."""
    from formation_env.envs.batch import DRAW_AHEAD

    kw = dict(num_envs=3, task={"max_episode_steps": 2})
    ours = gym.make_vec("Formation6DOF-v0", vectorization_mode="vector_entry_point",
                        autoreset_mode=mode, **kw)
    ref = gym.make_vec("Formation6DOF-v0", vectorization_mode="sync",
                       vector_kwargs={"autoreset_mode": mode}, **kw)
    a = np.full((3, 6), 0.2, dtype=np.float32)
    for seed in (3, None, [None, 17, None]):
        _same(ours.reset(seed=seed), ref.reset(seed=seed), f"reset {seed}")
        for t in range(3 * (DRAW_AHEAD + 2)):
            _same(ours.step(a), ref.step(a), f"step {t} after reset {seed}")


def _snapshot(out):
    """A deep copy of a step's or reset's output (arrays, dicts, object arrays, lists)."""
    import copy

    return copy.deepcopy(out)


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_what_a_step_hands_out_is_never_written_again(mode):
    # the batch steps into reused buffers: observations, rewards, flags and every info array a
    # step returned must stay as they were through the following steps and resets (a caller
    # such as a replay buffer keeps them)
    env = Formation6DOFVectorEnv(num_envs=N, max_episode_steps=LIMIT, autoreset_mode=mode)
    kept = [(env.reset(seed=3), None)]
    kept[0] = (kept[0], _snapshot(kept[0]))
    actions = mixed_actions(np.random.default_rng(7), N, STEPS)
    for t in range(STEPS):
        out = env.step(actions[t])
        kept.append((out, _snapshot(out)))
        if mode == AutoresetMode.DISABLED and (out[2] | out[3]).any():
            out = env.reset(options={"reset_mask": out[2] | out[3]})
            kept.append((out, _snapshot(out)))
    for k, (out, copy) in enumerate(kept):
        _same(out, copy, f"output {k} changed after it was returned")


def test_sb3_hands_out_nothing_it_writes_again():
    env = FormationSB3VecEnv(N, seed=1, max_episode_steps=LIMIT)
    kept = [env.reset()]
    kept = [(kept[0], _snapshot(kept[0]))]
    actions = mixed_actions(np.random.default_rng(8), N, STEPS)
    for t in range(STEPS):
        out = env.step(actions[t])
        kept.append((out, _snapshot(out)))
    for k, (out, copy) in enumerate(kept):
        _same(out, copy, f"output {k} changed after it was returned")


def test_parallel_batch_equals_single_envs():
    # a batch large enough for the threaded step (kernel.PARALLEL_MIN_ROWS rows) steps into
    # its reused buffers in place: still each single env bit for bit
    n = kernel.PARALLEL_MIN_ROWS + 3
    vec = Formation6DOFVectorEnv(num_envs=n, max_episode_steps=25)
    singles = [gym.make("Formation6DOF-v0", max_episode_steps=25) for _ in range(n)]
    obs, info = vec.reset(seed=100)
    ref = [s.reset(seed=100 + i) for i, s in enumerate(singles)]
    for i, (o, inf) in enumerate(ref):
        np.testing.assert_array_equal(obs[i], o)
        np.testing.assert_array_equal(info["state"][i], inf["state"])
    actions = mixed_actions(np.random.default_rng(9), n, 30, tumble=(1, 5))
    for t in range(30):
        obs, reward, term, trunc, info = vec.step(actions[t])
        for i, s in enumerate(singles):
            if t == 25:  # NEXT_STEP: the step after the time limit resets every env
                o, inf = s.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, inf = s.step(actions[t][i])
            np.testing.assert_array_equal(obs[i], o, err_msg=f"step {t} env {i}")
            assert (reward[i], term[i], trunc[i]) == (r, te, tr), f"step {t} env {i}"
            for key, value in inf.items():
                np.testing.assert_array_equal(info[key][i], value, err_msg=f"{t} {i} {key}")
