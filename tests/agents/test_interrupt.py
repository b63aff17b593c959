"""Ctrl-C / SIGTERM and crash-safe files, deterministically.

The signals are sent by the training process to itself at a chosen point -- in the middle of
writing a given file (a wrapped temporary file sends them halfway through its first write) or at
a given env step (a wrapped callback) -- never after a sleep, so every run takes the same path.
After each, the run folder must hold only complete files and ``--resume`` must continue it.
"""

from __future__ import annotations

import fnmatch
import io
import os
import signal
import subprocess
import sys

import pytest
import yaml

from agents import run_files
from agents.train import main

from .conftest import (
    ROOT,
    assert_run_intact,
    resume_args,
    run,
    saved_timesteps,
    train_args,
)
from .signal_at_step import install as signal_at_step

FINAL = "Formation6DOF-v0.zip"


class _SignalMidWrite(io.BufferedWriter):
    """A temporary file that, in its first write, writes half the bytes, flushes them to the
    file, sends ``count`` signals to this process and then writes the rest."""

    def __init__(self, path, count, signum, log):
        super().__init__(io.FileIO(path, "wb"))
        self._path, self._count, self._signum, self._log = path, count, signum, log
        self._fired = False

    def write(self, data):
        data = bytes(data)
        if self._fired or len(data) < 2:
            return super().write(data)
        self._fired = True
        half = len(data) // 2
        super().write(data[:half])
        self.flush()
        self._log.append((self._path.name, os.path.getsize(self._path)))
        for _ in range(self._count):
            os.kill(os.getpid(), self._signum)
        super().write(data[half:])
        return len(data)


@pytest.fixture
def signal_mid_write(monkeypatch):
    """``arm(pattern, count=1, signum=SIGINT)``: the first temporary file written for a file
    whose name matches ``pattern`` receives the signals in the middle of its first write.
    Returns the list of (temporary file, bytes on disk when the signals went)."""
    log: list[tuple[str, int]] = []
    armed: list[tuple[str, int, int]] = []
    original = run_files._open_temp

    def open_temp(path):
        final_name = path.name[1:].rsplit(".", 2)[0]  # .<name>.<pid>.tmp
        for k, (pattern, count, signum) in enumerate(armed):
            if fnmatch.fnmatch(final_name, pattern):
                del armed[k]
                return _SignalMidWrite(path, count, signum, log)
        return original(path)

    monkeypatch.setattr(run_files, "_open_temp", open_temp)

    def arm(pattern, count=1, signum=signal.SIGINT):
        armed.append((pattern, count, signum))
        return log

    return arm


def _only_run(log_folder):
    (run_dir,) = (log_folder / "sac").iterdir()
    return run_dir


def _resume_continues(run_dir, steps):
    """``--resume`` of the run continues its step count from ``steps``."""
    target = steps + 64
    summary = main(resume_args(run_dir, target))
    assert summary["timesteps"] >= target
    assert saved_timesteps(run_dir / FINAL) == summary["timesteps"]
    assert_run_intact(run_dir)


#: (file pattern, signals in the middle of writing it, expected step count of the final model)
#: with checkpoints, evaluations and the best model at 200 steps.
WRITES = [
    ("config.yml", 1, 0),  # written before training: no step is trained
    ("args.yml", 1, 0),
    ("rl_model_*_steps.zip", 1, 200),  # a checkpoint's model zip (inside torch.save)
    ("rl_model_vecnormalize_*_steps.pkl", 1, 200),  # ... and its VecNormalize statistics
    ("best_model.zip", 1, 200),
    ("best_model_vecnormalize.pkl", 1, 200),
    ("evaluations.npz", 1, 200),
]


@pytest.mark.parametrize(("pattern", "count", "steps"), WRITES, ids=[w[0] for w in WRITES])
def test_signal_while_writing_stops_cleanly(signal_mid_write, tmp_path, pattern, count, steps):
    """A Ctrl-C in the middle of a file write: the write completes, training stops at the next
    step boundary, the final save follows; every file is whole and the run resumes."""
    log = signal_mid_write(pattern, count)
    summary = main(train_args("sac", tmp_path, 1000))
    assert log and log[0][1] > 0  # the signal came with the temporary file partly written
    assert summary["interrupted"] and summary["stopped_by"] == "interrupted (Ctrl-C)"
    run_dir = _only_run(tmp_path)
    assert saved_timesteps(run_dir / FINAL) == summary["timesteps"] == steps
    assert_run_intact(run_dir)
    assert "final_evaluation" not in summary
    _resume_continues(run_dir, steps)


#: the final save: replay buffer, VecNormalize statistics, model zip (and then summary.yml)
FINAL_WRITES = ["replay_buffer.pkl", "vecnormalize.pkl", FINAL, "summary.yml"]


@pytest.mark.parametrize("pattern", FINAL_WRITES)
def test_more_signals_during_the_final_save_are_deferred(signal_mid_write, tmp_path, pattern,
                                                          monkeypatch):
    """Ctrl-C at step 250, then a second and a third one in the middle of the final save (and
    of summary.yml): they are deferred, the save completes and the process ends normally."""
    signal_at_step(250, signal.SIGINT, 1, monkeypatch.setattr)
    log = signal_mid_write(pattern, 2)
    summary = main(train_args("sac", tmp_path, 1000, "--save-replay-buffer"))
    assert log and log[0][1] > 0
    assert summary["interrupted"]
    run_dir = _only_run(tmp_path)
    steps = saved_timesteps(run_dir / FINAL)
    assert 250 <= steps == summary["timesteps"] < 260
    assert_run_intact(run_dir)
    assert yaml.safe_load((run_dir / "summary.yml").read_text())["timesteps"] == steps
    _resume_continues(run_dir, steps)


@pytest.mark.parametrize("pattern", [FINAL, "replay_buffer.pkl"])
def test_signal_during_the_final_save_of_a_finished_run(signal_mid_write, tmp_path, pattern):
    """A Ctrl-C only during the final save of a run that reached -n: the save completes and
    the final evaluation is skipped."""
    log = signal_mid_write(pattern, 1)
    summary = main(train_args("sac", tmp_path, 300, "--save-replay-buffer"))
    assert log
    run_dir = _only_run(tmp_path)
    assert saved_timesteps(run_dir / FINAL) == summary["timesteps"] >= 300
    assert "final_evaluation" not in summary
    assert_run_intact(run_dir)
    _resume_continues(run_dir, summary["timesteps"])


def test_third_signal_aborts_without_final_save_and_resumes_from_checkpoint(tmp_path,
                                                                            monkeypatch, capfd):
    """Three Ctrl-C outside a file write abort at once (exit status 130, no final save); the
    checkpoint before is whole and --resume continues from it."""
    signal_at_step(250, signal.SIGINT, 3, monkeypatch.setattr)
    with pytest.raises(SystemExit) as exc:
        main(train_args("sac", tmp_path, 1000))
    assert exc.value.code == 130
    captured = capfd.readouterr()  # the signal handler writes to file descriptor 2
    assert "aborted (3 x SIGINT): no final save" in captured.out
    assert "once more aborts without the final save" in captured.err
    run_dir = _only_run(tmp_path)
    assert not (run_dir / FINAL).exists()
    assert_run_intact(run_dir)
    _resume_continues(run_dir, 200)


def _cmd(step, name, count, log_folder, n, *extra):
    return [sys.executable, str(ROOT / "tests" / "agents" / "signal_at_step.py"), str(step),
            name, str(count), "--", *train_args("sac", log_folder, n, "--eval-freq", "-1", *extra)]


def test_ctrl_c_saves_and_resume_continues(tmp_path, capsys):
    """The whole process: Ctrl-C (SIGINT) at step 250 saves model, buffer and statistics and
    exits 0; --resume continues the step count, the replay buffer and the TensorBoard run."""
    out = run(_cmd(250, "SIGINT", 1, tmp_path, 1_000_000, "--save-replay-buffer"))
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "interrupted at" in out.stdout and "SIGINT" in out.stdout
    assert "stopping after this step" in out.stderr
    run_dir = tmp_path / "sac" / "Formation6DOF-v0_1"
    final = run_dir / FINAL
    steps = saved_timesteps(final)
    assert 250 <= steps < 260
    assert (run_dir / "replay_buffer.pkl").is_file()
    assert_run_intact(run_dir)

    target = steps + 300
    main(resume_args(run_dir, target))
    stdout = capsys.readouterr().out
    assert f"at {steps} steps -> {target}" in stdout
    assert "starts empty" not in stdout  # the replay buffer came back
    assert target <= saved_timesteps(final) < target + 2
    from stable_baselines3.common.save_util import load_from_pkl

    buffer = load_from_pkl(str(run_dir / "replay_buffer.pkl"))
    assert buffer.size() * buffer.n_envs >= target  # old and new transitions
    assert (run_dir / "resume1.monitor.csv").is_file()
    assert len(list((run_dir / "tb").iterdir())) == 1  # the same TensorBoard run continues
    ckpts = sorted(int(p.stem.split("_")[-2]) for p in run_dir.glob("rl_model_*_steps.zip"))
    assert ckpts[-1] > steps


def test_sigterm_is_a_ctrl_c(tmp_path, monkeypatch):
    signal_at_step(250, signal.SIGTERM, 1, monkeypatch.setattr)
    summary = main(train_args("sac", tmp_path, 1000, "--eval-freq", "-1"))
    run_dir = _only_run(tmp_path)
    assert summary["stopped_by"] == "interrupted (SIGTERM)"
    assert yaml.safe_load((run_dir / "summary.yml").read_text())["stopped_by"] == \
        "interrupted (SIGTERM)"
    assert 250 <= saved_timesteps(run_dir / FINAL) < 260
    assert_run_intact(run_dir)


def test_ctrl_c_to_the_process_group_spares_subproc_workers(tmp_path):
    """Ctrl-C in a terminal reaches every process of the group: the SubprocVecEnv workers
    ignore it, so the trainer can finish its step and save."""
    cmd = _cmd(250, "group:SIGINT", 1, tmp_path, 1_000_000, "--vec-env", "subproc",
               "--n-envs", "1")
    out = subprocess.run(cmd, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"},
                         capture_output=True, text=True, timeout=1800, start_new_session=True)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "interrupted at" in out.stdout
    run_dir = tmp_path / "sac" / "Formation6DOF-v0_1"
    assert 250 <= saved_timesteps(run_dir / FINAL) < 260
    assert_run_intact(run_dir)
