"""train.py end to end, in subprocesses: every algorithm, the run folder, Ctrl-C and resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from agents import ALGOS

from .conftest import ROOT, run, saved_timesteps, train_cmd


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_smoke_every_algorithm(algo, tmp_path):
    out = run(train_cmd(algo, tmp_path, 300))
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    (run_dir,) = (tmp_path / algo).iterdir()
    assert run_dir.name == "Formation6DOF-v0_1"
    for name in ("Formation6DOF-v0.zip", "best_model.zip", "rl_model_200_steps.zip",
                 "config.yml", "args.yml", "monitor.csv", "evaluations.npz", "summary.yml"):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "tb").rglob("events.out.tfevents.*"))
    assert saved_timesteps(run_dir / "Formation6DOF-v0.zip") >= 300
    if algo in ("ppo", "a2c"):  # the shipped configs normalise observations
        assert (run_dir / "vecnormalize.pkl").is_file()
    else:
        assert (run_dir / "replay_buffer.pkl").is_file()
    args = yaml.safe_load((run_dir / "args.yml").read_text())
    assert args["algo"] == algo and args["vec_env"] == "batched"
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["n_envs"] == 2 and config["n_timesteps"] == 300
    assert "success" in out.stdout  # the closing summary


def test_bad_hyperparameter_is_named(tmp_path):
    out = run(train_cmd("sac", tmp_path, 100, params=["learnig_rate:0.1"]))
    assert out.returncode != 0
    assert "learnig_rate" in out.stderr
    assert not (tmp_path / "sac").exists()  # nothing written for a bad config


def test_config_env_kwargs_reach_the_env_under_the_cli(tmp_path):
    """A config's env_kwargs apply; --env-kwargs merges over them section by section."""
    conf = tmp_path / "sac.yml"
    conf.write_text("Formation6DOF-v0:\n  env_kwargs:\n    actuators: {action_exponent: 3.0}\n"
                    "    task: {success_position: 2.0}\n")
    out = run(train_cmd("sac", tmp_path, 100, "--eval-freq", "-1", "--conf-file", str(conf),
                        "--env-kwargs", "max_episode_steps:100",
                        'task:{success_hold_time: 50.0}'))
    assert out.returncode == 0, out.stderr[-3000:]
    args = yaml.safe_load((tmp_path / "sac" / "Formation6DOF-v0_1" / "args.yml").read_text())
    assert args["env_kwargs"] == {
        "actuators": {"action_exponent": 3.0},
        "task": {"success_position": 2.0, "success_hold_time": 50.0},
        "max_episode_steps": 100,
    }


def test_tensorboard_has_reward_terms_and_success(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = run(train_cmd("sac", tmp_path, 1000, "--eval-freq", "-1"))
    assert out.returncode == 0, out.stderr[-3000:]
    (events,) = (tmp_path / "sac").rglob("events.out.tfevents.*")
    acc = EventAccumulator(str(events))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("episode/reward_velocity", "episode/reward_terminal", "rollout/success_rate",
                "episode/position_error", "episode/delta_v"):
        assert tag in tags, sorted(tags)


def test_interrupt_saves_and_resume_continues(tmp_path):
    """SIGINT (Ctrl-C) mid-run saves model and buffer; --resume continues the step count."""
    cmd = train_cmd("sac", tmp_path, 1_000_000, "--eval-freq", "-1")
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    run_dir = tmp_path / "sac" / "Formation6DOF-v0_1"
    deadline = time.time() + 120
    while not list(run_dir.glob("rl_model_*_steps.zip")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no checkpoint within 120 s"
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stdout[-2000:] + stderr[-2000:]
    assert "interrupted at" in stdout
    final = run_dir / "Formation6DOF-v0.zip"
    steps = saved_timesteps(final)
    assert 200 <= steps < 1_000_000
    assert (run_dir / "replay_buffer.pkl").is_file()

    target = steps + 300
    out = run([sys.executable, str(ROOT / "train.py"), "--resume", str(run_dir), "-n",
               str(target), "--no-progress", "--summary-episodes", "0"])
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert f"at {steps} steps -> {target}" in out.stdout
    assert "starting it empty" not in out.stdout  # the replay buffer came back
    assert target <= saved_timesteps(final) < target + 2
    from stable_baselines3.common.save_util import load_from_pkl

    buffer = load_from_pkl(str(run_dir / "replay_buffer.pkl"))
    assert buffer.size() * buffer.n_envs >= target  # old and new transitions
    assert (run_dir / "resume1.monitor.csv").is_file()
    assert len(list((run_dir / "tb").iterdir())) == 1  # the same TensorBoard run continues
    ckpts = sorted(int(p.stem.split("_")[-2]) for p in run_dir.glob("rl_model_*_steps.zip"))
    assert ckpts[-1] > steps
