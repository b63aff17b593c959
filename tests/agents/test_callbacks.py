"""The evaluation callback's best-model ranking (success first, then return) and stopping rule."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from stable_baselines3.common.callbacks import EvalCallback

from agents.callbacks import SuccessEvalCallback

from .conftest import run, train_cmd


class _Model:
    """Stands in for an SB3 model: records what was saved at which step."""

    def __init__(self):
        self.saved = []
        self.num_timesteps = 0

    def save(self, path):
        self.saved.append((str(path), self.num_timesteps))

    def get_env(self):
        return None


def _scripted(monkeypatch, evaluations):
    """Make EvalCallback._on_step append the scripted (successes, returns) evaluations."""
    it = iter(evaluations)

    def fake_on_step(self):
        successes, returns = next(it)
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(list(returns))
        self.evaluations_length.append([1] * len(returns))
        self.evaluations_successes.append(list(successes))
        return True

    monkeypatch.setattr(EvalCallback, "_on_step", fake_on_step)


def _drive(cb, model, n):
    """Run n evaluations; return whether training was told to continue after each."""
    cb.model = model
    out = []
    for k in range(n):
        model.num_timesteps = 1000 * (k + 1)
        cb.num_timesteps = model.num_timesteps
        out.append(cb._on_step())
    return out


def _cb(tmp_path, **kw):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    return SuccessEvalCallback(env, best_model_save_path=str(tmp_path), eval_freq=1, **kw)


def test_best_model_is_ranked_by_success_before_return(tmp_path, monkeypatch):
    _scripted(monkeypatch, [
        ([0, 0], [-10.0, -10.0]),   # 0 % success, best return so far
        ([1, 0], [-50.0, -50.0]),   # 50 %: better despite a far lower return
        ([0, 0], [-1.0, -1.0]),     # highest return, 0 %: not the best
        ([1, 0], [-20.0, -20.0]),   # 50 % again with a higher return: new best
    ])
    model = _Model()
    cb = _cb(tmp_path, stop_success=None)
    assert _drive(cb, model, 4) == [True] * 4
    assert [step for _, step in model.saved] == [1000, 2000, 4000]
    assert all(path.endswith("best_model.zip") for path, _ in model.saved)
    assert cb.best_key == (0.5, -20.0) and cb.best_timestep == 4000
    assert not cb.stopped_by_success


def test_stops_after_patience_consecutive_solved_evaluations(tmp_path, monkeypatch):
    _scripted(monkeypatch, [
        ([1] * 20, [0.0] * 20),                 # solved
        ([1] * 18 + [0] * 2, [0.0] * 20),       # 90 %: the streak breaks
        ([1] * 19 + [0], [0.0] * 20),           # 95 %: solved
        ([1] * 20, [0.0] * 20),                 # solved again: stop
    ])
    cb = _cb(tmp_path, stop_success=0.95, patience=2)
    assert _drive(cb, _Model(), 4) == [True, True, True, False]
    assert cb.stopped_by_success


def test_restore_recomputes_best_and_streak(tmp_path):
    np.savez(tmp_path / "evaluations.npz", timesteps=[10, 20, 30],
             results=[[-5.0], [-9.0], [-7.0]], ep_lengths=[[1], [1], [1]],
             successes=[[0.0], [1.0], [1.0]])
    cb = _cb(tmp_path, stop_success=0.95, patience=3)
    cb.restore(tmp_path / "evaluations.npz")
    assert cb.best_key == (1.0, -7.0) and cb.best_timestep == 30
    assert cb.solved_streak == 2


@pytest.mark.parametrize("kw", [{"stop_success": 0.0}, {"stop_success": 1.5}, {"patience": 0}])
def test_bad_rule_is_named(tmp_path, kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        _cb(tmp_path, **kw)


def test_train_stops_when_solved_and_says_so(tmp_path):
    """With tolerances any policy meets, the run ends after two evaluations, not at -n."""
    easy = ("task:{success_position: 1000.0, success_velocity: 10.0, success_attitude_deg: 180.0,"
            " success_rate_deg: 1000.0, success_hold_time: 1.0}")
    out = run(train_cmd("sac", tmp_path, 100_000, "--eval-episodes", "2", "--stop-patience", "2",
                        "--env-kwargs", "max_episode_steps:20", easy))
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    (run_dir,) = (tmp_path / "sac").iterdir()
    summary = yaml.safe_load((run_dir / "summary.yml").read_text())
    assert summary["stopped_by"].startswith("solved")
    assert summary["timesteps"] <= 400 + 2  # two evaluations at 200 and 400 steps
    assert summary["best_eval_success"] == 1.0
    assert "stopped by solved" in out.stdout


def test_success_eval_callback_reads_its_success_key():
    from agents.envs import make_raw_venv

    venv = make_raw_venv("Formation6DOF-v0", 1, "batched", 0, {})
    try:
        cb = SuccessEvalCallback(venv, success_key="formation_success", stop_success=None)
        for info in ({"is_success": True, "formation_success": False},
                     {"is_success": False, "formation_success": True}, {"is_success": True}):
            cb._log_success_callback({"done": True, "info": info}, {})
        cb._log_success_callback({"done": False, "info": {"formation_success": True}}, {})
        assert cb._is_success_buffer == [False, True]
    finally:
        venv.close()
