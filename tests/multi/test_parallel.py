"""FormationMulti6DOF as a PettingZoo ParallelEnv (skipped without the multi extra)."""

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test, parallel_seed_test

from formation_env import core
from formation_env.multi import formation as F
from formation_env.multi import parallel_env


@pytest.mark.parametrize("formation", sorted(F.FORMATIONS))
def test_parallel_api(formation):
    parallel_api_test(parallel_env(formation=formation), num_cycles=200)


def test_parallel_api_with_the_agent_indicator():
    parallel_api_test(parallel_env(formation="crossing", agent_indicator=True), num_cycles=50)


def test_parallel_seed():
    parallel_seed_test(lambda: parallel_env(formation="crossing"), num_cycles=100)


def _rollout(env, seed, steps, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [np.stack(list(obs.values()))]
    for _ in range(steps):
        act = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in env.agents}
        obs = env.step(act)[0]
        out.append(np.stack(list(obs.values())))
        if not env.agents:
            break
    return np.stack(out), env.plant.state


def test_same_seed_same_trajectory_and_seed_matters():
    a, xa = _rollout(parallel_env(), 5, 50)
    b, xb = _rollout(parallel_env(), 5, 50)
    c, _ = _rollout(parallel_env(), 6, 50)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(xa, xb)
    assert not np.array_equal(a[0], c[0])


def test_observation_row_is_the_core_observation_plus_neighbours():
    env = parallel_env(formation="tetrahedron", neighbours=3)
    obs, _ = env.reset(seed=1)
    plant, params = env.plant, env.adapter_spec.core_params
    st = core.from_physical(plant.state, params, np.c_[plant.target_p, plant.target_q])
    own = core.observation(st, params)
    for i, agent in enumerate(env.possible_agents):
        o = obs[agent]
        assert o.shape == env.observation_space(agent).shape == (own.shape[1] + 18,)
        np.testing.assert_array_equal(o[: own.shape[1]], own[i])
        # nearest neighbour first: its relative position is the shortest
        rel = o[own.shape[1]:].reshape(3, 6)[:, :3] * env.neighbour_scale
        dist = np.linalg.norm(rel, axis=1)
        assert (np.diff(dist) >= -1e-4).all()
        others = np.delete(st.x[:, core.L.P], i, 0) - st.x[i, core.L.P]
        assert dist[0] == pytest.approx(np.linalg.norm(others, axis=1).min(), rel=1e-5)


def _collide(env):
    """Drive the first two followers of a 2-follower env into each other: full force apart
    from the target, towards each other along y."""
    env.reset(seed=0)
    for _ in range(2000):
        p = env.plant.state[:, core.L.P]
        u = np.sign(p[::-1] - p) * [0, 1, 0]
        _, rew, term, trunc, info = env.step({a: np.r_[u[i], 0, 0, 0]
                                                for i, a in enumerate(env.agents)})
        if not env.agents:
            return rew, term, trunc, info
    raise AssertionError("no collision")


def test_follower_collision_ends_episode_and_pays_the_terminal_penalty():
    env = parallel_env(formation={"start": [[0, -10, 0], [0, -16, 0]],
                                  "target": [[0, -10, 0], [0, -16, 0]]})
    rew, term, trunc, info = _collide(env)
    assert all(term.values()) and not any(trunc.values())
    for a in env.possible_agents:
        assert info[a]["follower_collision"] and info[a]["termination"] == "follower_collision"
        assert info[a]["min_separation"] <= 2.0
        assert rew[a] < -100  # the terminal penalty (min(r, 0) - 2) / 0.01
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({})


def test_separation_term_in_reward():
    env = parallel_env(formation={"start": [[0, -10, 0], [0, -15, 0]],
                                  "target": [[0, -10, 0], [0, -15, 0]]})
    _, info = env.reset(seed=0)
    for a in env.possible_agents:
        d = info[a]["min_separation"]
        assert 3.0 < d < 7.0
        assert info[a]["reward_separation"] == pytest.approx(-(1 - d / 10.0))


def test_time_limit_truncates_all():
    env = parallel_env(task={"max_episode_steps": 3})
    env.reset(seed=0)
    for _ in range(3):
        _, _, term, trunc, _ = env.step({a: np.zeros(6) for a in env.agents})
    assert all(trunc.values()) and not any(term.values()) and env.agents == []


@pytest.mark.parametrize(("actions", "err", "match"), [
    ({"follower_0": np.zeros(6), "follower_1": np.zeros(6)}, ValueError,
     "missing \\['follower_2'\\]"),
    ({"follower_0": np.zeros(6), "follower_1": np.zeros(6), "follower_2": np.zeros(6),
      "leader": np.zeros(6)}, ValueError, "unknown \\['leader'\\]"),
    ({"follower_0": np.zeros(6), "follower_1": np.zeros(5), "follower_2": np.zeros(6)},
     ValueError, "actions\\['follower_1'\\]: action must have shape \\(6,\\)"),
    ({"follower_0": np.zeros(6), "follower_1": np.zeros(6), "follower_2": [0, 0, np.nan, 0, 0, 0]},
     ValueError, "actions\\['follower_2'\\]: action must be finite, got NaN/inf at index \\[2\\]"),
    (np.zeros((3, 6)), TypeError, "actions must be a dict"),
])
def test_bad_actions(actions, err, match):
    env = parallel_env()
    env.reset(seed=0)
    x = env.plant.state
    with pytest.raises(err, match=match):
        env.step(actions)
    np.testing.assert_array_equal(env.plant.state, x)  # nothing changed


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"neighbours": 3}, "neighbours must be an int in \\[0, n_followers - 1 = 2\\]"),
    ({"collision_radius": -1.0}, "collision_radius must be a finite number > 0 m"),
    ({"task": {"randomize_target": True}}, "randomize_target must be False"),
    ({"render_mode": "ansi"}, r"render_mode must be one of \['rgb_array', 'human'\] or None"),
    ({"formation": {"start": [[0, -10, 0], [0, -11, 0]], "target": [[0, 9, 0], [0, 19, 0]]}},
     "formation start: followers 0 and 1 are 1 m apart"),
])
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        parallel_env(**kwargs)


def test_bad_agent_name_and_seed():
    env = parallel_env()
    with pytest.raises(ValueError, match="unknown agent 'leader'"):
        env.action_space("leader")
    with pytest.raises(ValueError, match="seed must be an int >= 0"):
        env.reset(seed=-1)
