"""FormationMultiVecEnv: one SB3 row per follower, equal to the ParallelEnv's agents."""

import numpy as np
import pytest

from formation_env.dynamics import layout as L
from formation_env.multi.vec import FormationMultiVecEnv

STEPS = 40


def test_rows_equal_the_parallel_env_bit_for_bit():
    pytest.importorskip("pettingzoo")
    from formation_env.multi import parallel_env

    venv = FormationMultiVecEnv(2, seed=7, formation="crossing")
    obs = venv.reset()
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (STEPS, venv.num_envs, 6)).astype(np.float32)
    vec_obs, vec_rew = [obs], []
    for t in range(STEPS):
        obs, rew, _, _ = venv.step(acts[t])
        vec_obs.append(obs)
        vec_rew.append(rew)
    for g in range(2):
        env = parallel_env(formation="crossing")
        o, _ = env.reset(seed=7 + g)
        rows = slice(3 * g, 3 * g + 3)
        np.testing.assert_array_equal(np.stack(list(o.values())), vec_obs[0][rows])
        for t in range(STEPS):
            o, r, _, _, _ = env.step(dict(zip(env.possible_agents, acts[t, rows])))
            np.testing.assert_array_equal(np.stack(list(o.values())), vec_obs[t + 1][rows])
            np.testing.assert_array_equal(np.float32(list(r.values())), vec_rew[t][rows])


def test_auto_reset_of_an_ended_formation_only():
    venv = FormationMultiVecEnv(2, seed=0, task={"max_episode_steps": 5})
    venv.reset()
    for _ in range(4):
        _, _, done, _ = venv.step(np.zeros((6, 6), np.float32))
        assert not done.any()
    obs, _, done, infos = venv.step(np.zeros((6, 6), np.float32))
    assert done.all()
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] and info["episode"]["l"] == 5
        assert info["terminal_observation"].shape == obs[i].shape
        assert not np.array_equal(info["terminal_observation"], obs[i])


def test_collision_ends_the_formation_and_resets_it():
    geom = {"start": [[0, -10, 0], [0, -16, 0]], "target": [[0, -10, 0], [0, -16, 0]]}
    venv = FormationMultiVecEnv(1, seed=0, formation=geom)
    venv.reset()
    for _ in range(500):
        p = venv.plant.state[:, L.P]
        u = np.zeros((2, 6), np.float32)
        u[:, 1] = np.sign(p[::-1, 1] - p[:, 1])
        _, rew, done, infos = venv.step(u)
        if done.any():
            break
    assert done.all() and all(i["follower_collision"] for i in infos)
    assert not any(i["TimeLimit.truncated"] for i in infos) and (rew < -100).all()
    assert venv.plant.state[:, L.P][:, 1] == pytest.approx([-10, -16], abs=1.5)  # reset


def test_bad_input():
    with pytest.raises(ValueError, match="num_formations must be an int >= 1"):
        FormationMultiVecEnv(0)
    venv = FormationMultiVecEnv(1, seed=0)
    venv.reset()
    with pytest.raises(ValueError, match="action must have shape \\(3, 6\\)"):
        venv.step(np.zeros((2, 6)))
    bad = np.zeros((3, 6))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="action rows \\[1\\] contain NaN"):
        venv.step(bad)


def test_training_make_function():
    from agents.multi import is_multi, make_multi_venv

    assert is_multi("FormationMulti6DOF-v0") and is_multi("formation_env:FormationMulti6DOF-v0")
    assert not is_multi("Formation6DOF-v0")
    venv = make_multi_venv(2, 3, {"formation": "tetrahedron"})
    assert venv.num_envs == 8 and venv.reset().shape == (8, venv.observation_space.shape[0])


def test_formation_success_needs_every_follower_and_no_collision():
    from formation_env.multi.batch import make_batch

    batch = make_batch(2, formation="triangle")  # 2 formations x 3 followers
    out = batch.reset([0, 1], [np.random.default_rng(0), np.random.default_rng(1)])
    cases = [  # (per-row is_success, collided per formation) -> formation_success per formation
        ([1, 1, 1, 1, 1, 1], [False, False], [True, True]),
        ([1, 1, 0, 1, 1, 1], [False, False], [False, True]),
        ([1, 1, 1, 1, 1, 1], [False, True], [True, False]),
        ([0, 0, 0, 0, 0, 0], [False, False], [False, False]),
    ]
    for rows, collided, want in cases:
        res = out.res._replace(is_success=np.array(rows, dtype=bool))
        infos = batch.infos(out._replace(res=res, collided=np.array(collided)))
        got = [info["formation_success"] for info in infos]
        assert got == np.repeat(want, 3).tolist()
        assert [info["is_success"] for info in infos] == [bool(r) for r in rows]


def test_agent_indicator_appends_the_one_hot_follower_index():
    plain = FormationMultiVecEnv(2, seed=3, formation="crossing")
    marked = FormationMultiVecEnv(2, seed=3, formation="crossing", agent_indicator=True)
    width = plain.observation_space.shape[0]
    assert marked.observation_space.shape == (width + 3,)
    np.testing.assert_array_equal(marked.observation_space.low[width:], 0.0)
    np.testing.assert_array_equal(marked.observation_space.high[width:], 1.0)
    obs = [plain.reset(), marked.reset()]
    acts = np.random.default_rng(1).uniform(-1, 1, (5, 6, 6)).astype(np.float32)
    for a in acts:
        obs += [plain.step(a)[0], marked.step(a)[0]]
    for p, m in zip(obs[::2], obs[1::2]):
        np.testing.assert_array_equal(m[:, :width], p)  # the rest unchanged, bit for bit
        np.testing.assert_array_equal(m[:, width:], np.tile(np.eye(3), (2, 1)))
        assert marked.observation_space.contains(m[0])
    with pytest.raises(TypeError, match="agent_indicator must be True or False, got int 1"):
        FormationMultiVecEnv(1, agent_indicator=1)


def test_avoidance_field_replaces_the_velocity_term_and_is_observed():
    guided = {"observation": {"guidance_features": True}}
    plain = FormationMultiVecEnv(1, seed=4, formation="crossing", **guided)
    field = FormationMultiVecEnv(1, seed=4, formation="crossing", avoidance_speed=0.2, **guided)
    width = plain.observation_space.shape[0]
    from formation_env.multi.batch import _V_GUIDE, _V_GUIDE_FINE
    guide = np.zeros(width, bool)
    guide[_V_GUIDE] = guide[_V_GUIDE_FINE] = True
    scale = field.config.observation.velocity_scale
    assert field.observation_space.shape == (width + 3,)
    plain.reset(), field.reset()
    rng = np.random.default_rng(3)
    seen_on = False
    for _ in range(400):  # towards the centre: the followers come within 20 m of each other
        a = rng.uniform(-0.3, 0.3, (3, 6)).astype(np.float32)
        p = field.plant.state[:, L.P]
        a[:, :3] = np.clip((np.array([0.0, 50.0, 0.0]) - p) * 0.05, -1, 1)
        op, rp, done, _ = plain.step(a)
        of, rf, _, inf = field.step(a)
        if done.any():  # a collision: the terminal penalty is priced from the reward
            break
        np.testing.assert_array_equal(of[:, :width][:, ~guide], op[:, ~guide])
        change = np.array([i["reward_avoidance"] for i in inf])
        va = of[:, width:] * scale
        # the observed guidance error is the one the reward prices: v - v_c - v_a
        np.testing.assert_allclose(of[:, _V_GUIDE] * scale, op[:, _V_GUIDE] * scale - va,
                                   atol=1e-6)
        off = ~(np.abs(va) > 0).any(1)
        np.testing.assert_array_equal(of[off, :width][:, guide], op[off][:, guide])
        np.testing.assert_allclose(rf, rp + change, rtol=1e-6, atol=1e-6)  # float32 rewards
        assert ((change != 0) == (np.abs(va) > 0).any(1)).all()
        seen_on |= bool((change != 0).any())
    assert seen_on
    with pytest.raises(ValueError, match="followers 0 and 1 are 20 m apart, within the "
                                         "avoidance_radius 25 m"):
        FormationMultiVecEnv(1, formation={"start": [[0, -10, 0], [0, -40, 0]],
                                           "target": [[0, 10, 0], [0, 30, 0]]},
                             avoidance_speed=0.1, avoidance_radius=25.0)
