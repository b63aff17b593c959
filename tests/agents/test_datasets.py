"""agents.datasets: a small Minari dataset of PD+ episodes, written and read back with Minari's
own API (``minari.load_dataset``, ``recover_environment``), offline (the ``data`` extra)."""

from __future__ import annotations

import numpy as np
import pytest

minari = pytest.importorskip("minari")

from agents import datasets  # noqa: E402

STEPS = 40


@pytest.fixture(scope="module")
def root(tmp_path_factory, monkeypatch_module):
    path = tmp_path_factory.mktemp("minari")
    monkeypatch_module.setenv("MINARI_DATASETS_PATH", str(path))
    datasets.generate("pd", "hard", episodes=3, seed=7, batch=2, root=path,
                      env_extra={"task": {"max_episode_steps": STEPS}}, progress=False)
    return path


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_minari_loads_the_dataset_and_its_metadata(root):
    ds = minari.load_dataset("formation/hard/pd-v0")
    assert "formation/hard/pd-v0" in minari.list_local_datasets()
    assert ds.total_episodes == 3 and ds.total_steps == 3 * STEPS
    meta = ds.storage.get_episode_metadata(ds.episode_indices)
    assert [m["seed"] for m in meta] == [7, 8, 9]
    assert ds.spec.env_spec.id == "Formation6DOF-v0"
    assert ds.spec.env_spec.kwargs["scenario"] == "hard"
    ep = next(ds.iterate_episodes())
    assert ep.observations.shape == (STEPS + 1, 41) and ep.actions.shape == (STEPS, 6)
    assert ep.truncations[-1] and not ep.truncations[:-1].any() and not ep.terminations.any()
    assert ep.infos["state"].shape == (STEPS + 1, 26)
    assert ep.infos["position_error"].shape == (STEPS + 1,)
    assert np.all(np.abs(ep.actions) <= 1.0)


def test_recovered_env_replays_the_episode(root):
    """The stored spec rebuilds the env: reset with the episode's seed gives its first
    observation, and its actions replayed give its observations and rewards."""
    ds = minari.load_dataset("formation/hard/pd-v0")
    env = ds.recover_environment()
    assert env.unwrapped.adapter_spec.config.scenario.actuators.max_force == pytest.approx(0.1)
    ep = list(ds.iterate_episodes())[1]
    obs, _ = env.reset(seed=8)
    np.testing.assert_array_equal(obs, ep.observations[0])
    rewards = []
    for a in ep.actions:
        obs, r, _, _, _ = env.step(a)
        rewards.append(r)
    np.testing.assert_allclose(obs, ep.observations[-1], rtol=0, atol=1e-6)
    np.testing.assert_allclose(rewards, ep.rewards, rtol=1e-6, atol=1e-9)
    env.close()


def test_transitions_pair_each_observation_with_its_action(root):
    ds = minari.load_dataset("formation/hard/pd-v0")
    obs, act = datasets.transitions(ds)
    assert obs.shape == (3 * STEPS, 41) and act.shape == (3 * STEPS, 6)
    ep = next(ds.iterate_episodes())
    np.testing.assert_array_equal(obs[:STEPS], ep.observations[:-1])


def test_ids_and_kwargs():
    assert datasets.dataset_id("default", "mpc") == "formation/default/mpc-v0"
    assert datasets.dataset_id("hard", "logs/bc/hard.pt") == "formation/hard/hard-v0"
    kw = datasets.env_kwargs_for("realistic", {"observation": {"clip": 5.0}})
    assert kw["scenario"] == "realistic"
    assert kw["observation"] == {"guidance_features": True, "time_to_go": True, "clip": 5.0}
    with pytest.raises(ValueError, match="neither a controller"):
        datasets.make_policy("no-such-policy", 1, 0, kw)


def test_controller_builds_the_mpc_with_a_longer_hold():
    pytest.importorskip("cvxpy")
    pytest.importorskip("clarabel")
    from agents.envs import make_venv

    kw = datasets.env_kwargs_for("default", {"task": {"max_episode_steps": 400}})
    venv = make_venv(datasets.ENV_ID, 1, "auto", 0, kw)
    try:
        mpc = datasets.controller("mpc", venv, {"margin_p": 0.5, "hold_time": 360.0})
        assert mpc.margin_p == 0.5 and mpc.transfer_tpl.hold_steps == 360
        assert datasets.controller("mpc", venv).transfer_tpl.hold_steps == 300
        with pytest.raises(ValueError, match="hold_time is an MPC setting"):
            datasets.controller("pd", venv, {"hold_time": 360.0})
    finally:
        venv.close()
