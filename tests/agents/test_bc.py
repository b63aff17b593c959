"""agents.bc: the cloned policy (fit, predict, save / load), DAgger's labelling and the whole
recipe on short episodes with PD+ as the expert (the MPC's episodes are too long for a test:
its transfer ends with the 300 s hold)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("minari")
torch = pytest.importorskip("torch")

from agents import bc, datasets  # noqa: E402

STEPS = 40
SHORT = {"task": {"max_episode_steps": STEPS}}


def test_fit_learns_a_linear_map_and_predict_matches_the_torch_forward():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, 5)).astype(np.float32)
    act = np.tanh(obs @ rng.normal(size=(5, 2)) * 0.3).astype(np.float32)
    pol = bc.BCPolicy(5, 2, (32, 32))
    pol.set_normalisation(obs)
    losses = bc.fit(pol, obs, act, epochs=40, batch_size=256, lr=3e-3, seed=0)
    assert losses[-1] < 0.1 * losses[0]
    a, state = pol.predict(obs[:7])
    assert a.shape == (7, 2) and state is None
    with torch.no_grad():
        ref = pol.forward(torch.as_tensor(obs[:7])).numpy()
    np.testing.assert_allclose(a, ref, rtol=0, atol=1e-5)
    assert pol.predict(obs[0])[0].shape == (2,)


def test_fit_is_seeded():
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(500, 4)).astype(np.float32)
    act = np.tanh(obs[:, :2]).astype(np.float32)
    out = []
    for _ in range(2):
        torch.manual_seed(3)
        pol = bc.BCPolicy(4, 2, (16,))
        out.append(bc.fit(pol, obs, act, epochs=3, batch_size=64, seed=5))
    assert out[0] == out[1]


def test_save_and_load_give_the_same_actions(tmp_path):
    pol = bc.BCPolicy(6, 3, (8, 8), env_kwargs={"scenario": "hard"}, meta={"seed": 2})
    pol.set_normalisation(np.random.default_rng(0).normal(size=(50, 6)).astype(np.float32))
    path = bc.save(pol, tmp_path / "p.pt")
    back = bc.load(path)
    x = np.random.default_rng(1).normal(size=(4, 6)).astype(np.float32)
    np.testing.assert_array_equal(pol.predict(x)[0], back.predict(x)[0])
    assert back.env_kwargs == {"scenario": "hard"} and back.meta == {"seed": 2}


def test_label_episodes_labels_the_policys_states_with_the_expert():
    """The policy (zero actions) flies; PD+ labels: its labels are what PD+ outputs on those
    states, not zeros."""
    from agents import CONTROLLERS

    kw = datasets.env_kwargs_for("default", SHORT)
    pol = bc.BCPolicy(41, 6, (8,), env_kwargs=kw)
    with torch.no_grad():
        for p in pol.net.parameters():
            p.zero_()
    obs, labels, stats = bc.label_episodes(pol, "default", 3, 11, CONTROLLERS["pd"], batch=2)
    assert obs.shape == (3 * STEPS, 41) and labels.shape == (3 * STEPS, 6)
    assert np.abs(labels).max() > 0.1
    assert stats["success_rate"] == 0.0 and stats["delta_v"] == pytest.approx(0.0, abs=1e-12)


def test_the_recipe_clones_and_runs_dagger_on_a_small_pd_dataset(tmp_path):
    cfg = {"expert": "pd", "expert_kwargs": {}, "dataset_name": None,
           "episode_steps": STEPS, "dataset_episodes": 3, "epochs": 2,
           "dagger_iterations": 1, "dagger_episodes": 2, "dagger_epochs": 2,
           "net_arch": [16]}
    stages = []
    pol, rec = bc.train("default", 0, cfg, root=tmp_path, log=lambda *_: None,
                        on_stage=lambda p, s: stages.append(s))
    assert stages == ["clone", "dagger1"]
    hist = rec["history"]
    assert hist[0]["samples"] == 3 * STEPS  # the expert's three whole episodes
    # the policy's two flights, labelled step by step (an episode may end early)
    assert 3 * STEPS + 2 <= hist[1]["samples"] <= 5 * STEPS
    assert pol.env_kwargs["task"] == {"max_episode_steps": STEPS}
    assert (tmp_path / "formation" / "default" / f"pd_{STEPS}steps-v0").is_dir()
    path = bc.save(pol, tmp_path / "pd.pt")
    assert bc.load(path).meta["history"][1]["stage"] == "dagger 1"
