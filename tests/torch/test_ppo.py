"""The on-device PPO (agents/torch_ppo.py) runs end to end, its settings checked, seeded runs
repeat."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from agents.torch_ppo import PPOConfig, main, train  # noqa: E402

TINY = dict(num_envs=8, num_steps=16, total_steps=256, num_minibatches=4, update_epochs=2,
            max_episode_steps=10, pool_episodes=4, threads=1)


def test_tiny_run_learns_end_to_end_and_repeats():
    a = train(PPOConfig(**TINY), log=lambda s: None)
    b = train(PPOConfig(**TINY), log=lambda s: None)
    assert len(a["history"]) == 2
    last = a["history"][-1]
    # a 10-step limit: each env ends at steps 10 (iteration 1), 20 and 30 (iteration 2)
    assert [r["episodes"] for r in a["history"]] == [8, 16]
    assert last["mean_length"] == 10.0
    assert math.isfinite(last["mean_return"]) and math.isfinite(last["value_loss"])
    assert [r["mean_return"] for r in a["history"]] == [r["mean_return"] for r in b["history"]]
    for p, q in zip(a["agent"].parameters(), b["agent"].parameters()):
        assert torch.equal(p, q)
    assert next(a["agent"].parameters()).device.type == "cpu"


@pytest.mark.parametrize("field, value, match", [
    ("num_envs", 0, "num_envs must be an int >= 1"),
    ("gamma", 1.5, r"gamma must be in \(0, 1\]"),
    ("num_minibatches", 3, "num_minibatches .* must divide"),
    ("dtype", "float16", "dtype must be"),
    ("threads", -1, "threads must be"),
])
def test_bad_settings_are_named(field, value, match):
    with pytest.raises(ValueError, match=match):
        train(PPOConfig(**{**TINY, field: value}))


def test_cli(tmp_path):
    out = main(["--num-envs", "4", "--num-steps", "8", "--total-steps", "32",
                "--num-minibatches", "2", "--update-epochs", "1", "--max-episode-steps", "5",
                "--threads", "1", "--save", str(tmp_path / "agent.pt")])
    assert out["history"][-1]["episodes"] > 0
    assert (tmp_path / "agent.pt").is_file()
