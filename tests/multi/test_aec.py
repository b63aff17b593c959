"""FormationMulti6DOF's PettingZoo module convention: env() / raw_env() (AEC through
parallel_to_aec), parallel_env(), rendering (skipped without the multi extra)."""

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.test import api_test, parallel_api_test, render_test
from pettingzoo.utils import parallel_to_aec

from formation_env import multi
from formation_env.multi import env, parallel_env, raw_env

SHORT = {"task": {"max_episode_steps": 20}}


def test_module_convention():
    assert {"env", "raw_env", "parallel_env"} <= set(multi.__all__)
    for make in (env, raw_env):
        e = make(**SHORT)
        assert isinstance(e, AECEnv) and e.metadata["name"] == "formation_multi_6dof_v0"
        assert e.possible_agents == [f"follower_{i}" for i in range(3)]
    assert isinstance(parallel_env(), ParallelEnv)


@pytest.mark.parametrize("kwargs", [SHORT, {"formation": "crossing", "agent_indicator": True,
                                            **SHORT}])
def test_aec_api(kwargs):
    api_test(env(**kwargs), num_cycles=30)


def test_parallel_api_with_rendering():
    parallel_api_test(parallel_env(render_mode="rgb_array", **SHORT), num_cycles=25)


def test_aec_steps_are_the_parallel_steps():
    """The AEC env collects every live agent's action, then steps the formation once: the same
    rewards and observations as the parallel env with the same seed and actions."""
    par, aec = parallel_env(**SHORT), env(**SHORT)
    par.reset(seed=4)
    aec.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        actions = {a: rng.uniform(-1, 1, 6).astype(np.float32) for a in par.agents}
        obs, rewards, *_ = par.step(actions)
        for agent in list(aec.agents):
            aec.step(actions[agent])
        for agent in par.possible_agents:
            np.testing.assert_array_equal(aec.observe(agent), obs[agent])
            assert aec.rewards[agent] == rewards[agent]


def test_render_rgb_array():
    e = parallel_env(render_mode="rgb_array", **SHORT)
    assert e.metadata["render_modes"] == ["rgb_array", "human"]
    assert e.render_mode == "rgb_array"
    e.reset(seed=0)
    for _ in range(3):
        e.step({a: e.action_space(a).sample() for a in e.agents})
    frame = e.render()
    assert frame.shape == (3 * 320, 640, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # something is drawn
    e.close()
    a = env(render_mode="rgb_array", **SHORT)
    a.reset(seed=0)
    assert a.render().shape == frame.shape
    with pytest.warns(UserWarning, match="without specifying any render mode"):
        assert parallel_env(**SHORT).render() is None


def test_pettingzoo_render_test():
    render_test(lambda render_mode=None: env(render_mode=render_mode, **SHORT))


def test_human_mode_shows_the_frame(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    e = parallel_env(render_mode="human", **SHORT)
    e.reset(seed=0)
    e.step({a: e.action_space(a).sample() for a in e.agents})  # renders itself
    assert e.render() is None
    window = e._renderers[-1]._window
    assert window is not None and window[1].get_array().shape == (3 * 320, 640, 3)
    e.close()
    assert e._renderers is None


def test_parallel_to_aec_of_the_parallel_env_is_raw_env():
    a, b = raw_env(**SHORT), parallel_to_aec(parallel_env(**SHORT))
    assert type(a) is type(b) and type(a.unwrapped) is type(b.unwrapped)
