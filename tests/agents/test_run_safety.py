"""What ends a run saves it: a closed stdout pipe (``| tee`` killed first, ``| head``), SIGHUP,
an exception inside ``model.learn``; the run folder's lock, its manifest (checked before any
unpickling), the replay buffer flag, ``-tb``; the one-line refusals of bad paths and devices.

Every signal is sent at a chosen env step (``signal_at_step``), never after a sleep; the pipe is
closed before the child writes anything, so every run takes the same path.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys

import pytest
import yaml

from agents import callbacks
from agents.train import main

from .conftest import (
    ROOT,
    assert_run_intact,
    resume_args,
    saved_timesteps,
    train_args,
)
from .signal_at_step import install as signal_at_step

FINAL = "Formation6DOF-v0.zip"


def _signal_cmd(algo, step, name, log_folder, n, *extra):
    return [sys.executable, str(ROOT / "tests" / "agents" / "signal_at_step.py"), str(step),
            name, "1", "--", *train_args(algo, log_folder, n, "--eval-freq", "-1", "--verbose",
                                         "1", *extra)]


def _run_with_closed_stdout(cmd, timeout=1800):  # a hang guard only
    """Run ``cmd`` with a stdout pipe whose reading end is closed at once (``| tee`` killed,
    ``| head`` done): every write to stdout fails with EPIPE. Returns (exit status, stderr)."""
    proc = subprocess.Popen(cmd, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    _, err = proc.communicate(timeout=timeout)
    return proc.returncode, err.decode(errors="replace")


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_ctrl_c_after_the_pipe_closed_saves_and_resumes(algo, tmp_path):
    """``train.py ... | tee log``, tee killed first, then Ctrl-C: the interrupt's messages go
    nowhere, the run is saved (exit 0) and --resume continues it."""
    rc, err = _run_with_closed_stdout(_signal_cmd(algo, 250, "SIGINT", tmp_path, 1_000_000))
    assert rc == 0, err[-3000:]
    assert "stopping after this step" in err  # the handler's line on stderr still came
    run_dir = tmp_path / algo / "Formation6DOF-v0_1"
    steps = saved_timesteps(run_dir / FINAL)
    assert steps >= 250
    assert yaml.safe_load((run_dir / "summary.yml").read_text())["stopped_by"] == \
        "interrupted (Ctrl-C)"
    assert_run_intact(run_dir)
    summary = main(resume_args(run_dir, steps + 200))
    assert saved_timesteps(run_dir / FINAL) == summary["timesteps"] >= steps + 200


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_run_into_a_closed_pipe_finishes_and_saves(algo, tmp_path):
    """``train.py ... | head -1``: SB3's tables and the summary hit a closed pipe; the run
    trains to -n, saves and exits 0."""
    cmd = [sys.executable, str(ROOT / "train.py"),
           *train_args(algo, tmp_path, 300, "--verbose", "1")]
    rc, err = _run_with_closed_stdout(cmd)
    assert rc == 0, err[-3000:]
    run_dir = tmp_path / algo / "Formation6DOF-v0_1"
    assert saved_timesteps(run_dir / FINAL) >= 300
    assert (run_dir / "summary.yml").is_file()
    assert_run_intact(run_dir)


def test_sighup_with_the_terminal_gone_saves_and_exits_0(tmp_path):
    """A closed SSH session: SIGHUP, and stdout leads nowhere; the run is saved, exit 0."""
    rc, err = _run_with_closed_stdout(_signal_cmd("ppo", 250, "SIGHUP", tmp_path, 1_000_000))
    assert rc == 0, err[-3000:]
    run_dir = tmp_path / "ppo" / "Formation6DOF-v0_1"
    assert saved_timesteps(run_dir / FINAL) >= 250
    assert yaml.safe_load((run_dir / "summary.yml").read_text())["stopped_by"] == \
        "interrupted (SIGHUP)"
    assert_run_intact(run_dir)


def test_pipe_safe_stream_drops_output_after_the_first_failure():
    class Broken:
        def __init__(self):
            self.calls = 0

        def write(self, text):
            self.calls += 1
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            raise BrokenPipeError(32, "Broken pipe")

    raw = Broken()
    stream = callbacks.PipeSafeStream(raw)
    assert stream.write("a") == 1 and stream.broken
    stream.write("b")
    stream.flush()
    assert raw.calls == 1  # silent after the first failure


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_sighup_is_a_ctrl_c(algo, tmp_path, monkeypatch):
    """A closed terminal or SSH session (SIGHUP) stops and saves like Ctrl-C."""
    signal_at_step(250, signal.SIGHUP, 1, monkeypatch.setattr)
    summary = main(train_args(algo, tmp_path, 1000, "--eval-freq", "-1"))
    run_dir = tmp_path / algo / "Formation6DOF-v0_1"
    assert summary["stopped_by"] == "interrupted (SIGHUP)"
    assert saved_timesteps(run_dir / FINAL) == summary["timesteps"] >= 250
    assert_run_intact(run_dir)
    assert signal.getsignal(signal.SIGHUP) is not callbacks.INTERRUPTS._handle  # restored


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_an_exception_inside_learn_saves_the_run_then_raises(algo, tmp_path, monkeypatch,
                                                             capsys):
    from agents.callbacks import EpisodeInfoCallback

    original = EpisodeInfoCallback._on_step

    def failing(self):
        if self.num_timesteps >= 250:
            raise RuntimeError("the env broke")
        return original(self)

    monkeypatch.setattr(EpisodeInfoCallback, "_on_step", failing)
    with pytest.raises(RuntimeError, match="the env broke"):
        main(train_args(algo, tmp_path, 1000, "--eval-freq", "-1"))
    err = capsys.readouterr().err
    run_dir = tmp_path / algo / "Formation6DOF-v0_1"
    steps = saved_timesteps(run_dir / FINAL)
    assert steps >= 250
    line = f"error: training failed (RuntimeError: the env broke); saved {run_dir} at {steps}"
    assert line in err
    assert "--resume" in err
    assert_run_intact(run_dir)
    monkeypatch.setattr(EpisodeInfoCallback, "_on_step", original)
    assert main(resume_args(run_dir, steps + 100))["timesteps"] >= steps + 100


# --- the lock ----------------------------------------------------------------------------------
HOLD_LOCK = """
import fcntl, os, sys
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
os.ftruncate(fd, 0)
os.write(fd, f"{os.getpid()}\\n".encode())
print("locked", flush=True)
sys.stdin.read()
"""


@pytest.fixture
def run_copy(sac_run, tmp_path):
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(sac_run, copy)
    return copy


def test_a_second_resume_of_a_locked_run_is_refused(run_copy):
    """Another process holds the run's lock: --resume is refused with one line naming it, and
    writes nothing; once that process ends, the resume proceeds."""
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(run_copy / ".train.lock")],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        before = {p.name: p.stat().st_mtime_ns for p in run_copy.iterdir()}
        with pytest.raises(SystemExit) as exc:
            main(resume_args(run_copy, 500))
        text = str(exc.value)
        assert text.startswith("error: ") and "\n" not in text
        assert f"in use by process {holder.pid}" in text
        assert {p.name: p.stat().st_mtime_ns for p in run_copy.iterdir()} == before
    finally:
        holder.stdin.close()
        holder.wait(timeout=300)
    assert main(resume_args(run_copy, 500))["timesteps"] >= 500


def test_a_running_training_holds_its_lock(tmp_path, monkeypatch):
    """While a run trains, its folder is locked (checked from inside the run)."""
    from agents.callbacks import EpisodeInfoCallback
    from agents.train import RunError, lock_run_dir

    seen = []
    original = EpisodeInfoCallback._on_step

    def probe(self):
        if not seen and self.num_timesteps >= 100:
            run_dir = tmp_path / "sac" / "Formation6DOF-v0_1"
            try:
                lock_run_dir(run_dir)
            except RunError as err:
                seen.append(str(err))
        return original(self)

    monkeypatch.setattr(EpisodeInfoCallback, "_on_step", probe)
    main(train_args("sac", tmp_path, 200, "--eval-freq", "-1"))
    assert seen and f"in use by process {os.getpid()}" in seen[0]


# --- the manifest ------------------------------------------------------------------------------
def _resume_error(run_dir, *extra):
    with pytest.raises(SystemExit) as exc:
        main(resume_args(run_dir, 500, *extra))
    text = str(exc.value)
    assert text.startswith("error: ") and "\n" not in text, text
    return text


def test_a_truncated_config_is_refused(run_copy):
    """The truncation that dropped ``normalize:`` (training with VecNormalize, evaluation
    without) is refused, and config.yml is not rewritten."""
    config = run_copy / "config.yml"
    text = config.read_text()
    config.write_text(text[: text.index("normalize")] if "normalize" in text else text[:20])
    damaged = config.read_bytes()
    message = _resume_error(run_copy)
    assert "config.yml" in message and "manifest.json records" in message
    assert config.read_bytes() == damaged


def test_an_altered_args_yml_of_the_same_size_is_refused(run_copy):
    args = run_copy / "args.yml"
    data = bytearray(args.read_bytes())
    data[-2] = ord("7") if data[-2] != ord("7") else ord("8")
    args.write_bytes(bytes(data))
    assert "args.yml: its SHA-256 differs from manifest.json's" in _resume_error(run_copy)


def test_a_truncated_evaluations_npz_restarts_the_history(run_copy, capsys):
    npz = run_copy / "evaluations.npz"
    npz.write_bytes(npz.read_bytes()[:100])
    summary = main(resume_args(run_copy, 600, "--eval-freq", "200"))
    out = capsys.readouterr().out
    assert "resume: evaluations.npz is damaged" in out and "starts afresh" in out
    assert summary["timesteps"] >= 600
    assert_run_intact(run_copy)  # written anew at the next evaluation


def test_a_damaged_npz_without_manifest_restarts_the_history(run_copy, capsys):
    """A run from before manifests: the npz that blocked the resume with KeyError."""
    import numpy as np

    (run_copy / "manifest.json").unlink()
    np.savez(run_copy / "evaluations.npz", timesteps=np.array([200]))  # no 'results'
    main(resume_args(run_copy, 500))
    assert "resume: evaluations.npz is damaged (KeyError" in capsys.readouterr().out


class _Payload:
    """A pickle that runs code when it is loaded (writes the marker file)."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_crafted_vecnormalize_is_not_unpickled(run_copy):
    """A vecnormalize.pkl replaced by one that runs code: the manifest refuses it before it is
    unpickled (the resume's damage check, check_run_files for the evaluation)."""
    marker = run_copy.parent / "code_ran"
    vecnorm = run_copy / "vecnormalize.pkl"
    vecnorm.write_bytes(pickle.dumps(_Payload(str(marker))))
    text = _resume_error(run_copy)
    assert "vecnormalize.pkl" in text and "damaged" in text
    with pytest.raises(callbacks.RunFileError, match=r"vecnormalize\.pkl: .*refusing to load it"):
        callbacks.check_run_files(run_copy, ["Formation6DOF-v0.zip", "vecnormalize.pkl"])
    assert not marker.exists()


def test_check_run_files(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    callbacks.track_manifest(run_dir, new_run=True)
    try:
        callbacks.write_file(run_dir / "a.yml", lambda f: f.write(b"x: 1\n"))
        callbacks.write_file(run_dir / "a.yml", lambda f: f.write(b"x: 22\n"))
    finally:
        callbacks.untrack_manifest(run_dir)
    callbacks.check_run_files(run_dir, ["a.yml", "missing.yml"])  # missing: the caller's
    manifest = callbacks.read_manifest(run_dir)
    assert manifest["files"]["a.yml"]["previous"]["size"] == 5  # a crash before the move
    (run_dir / "a.yml").write_bytes(b"x: 1\n")  # the previous version is accepted
    callbacks.check_run_files(run_dir, ["a.yml"])
    (run_dir / "a.yml").write_bytes(b"x: 333\n")
    with pytest.raises(callbacks.RunFileError, match=r"a.yml: 7 bytes, manifest.json records 6"):
        callbacks.check_run_files(run_dir, ["a.yml"])
    (run_dir / "other.pkl").write_bytes(b"x")
    with pytest.raises(callbacks.RunFileError, match=r"not recorded in manifest\.json"):
        callbacks.check_run_files(run_dir, ["other.pkl"])
    (run_dir / "manifest.json").write_text("{")
    with pytest.raises(callbacks.RunFileError, match=r"manifest\.json: damaged"):
        callbacks.check_run_files(run_dir, ["a.yml"])


# --- the replay buffer and TensorBoard flags --------------------------------------------------
def test_no_replay_buffer_without_the_flag_and_resume_says_so(sac_run, tmp_path, capsys):
    import shutil

    assert not list(sac_run.glob("*replay_buffer*"))  # the default: none written
    run_dir = tmp_path / "run"
    shutil.copytree(sac_run, run_dir)
    main(resume_args(run_dir, 500))
    lines = [line for line in capsys.readouterr().out.splitlines() if "replay buffer" in line]
    assert lines == ["resume: replay buffer starts empty: the run does not save it "
                     "(--save-replay-buffer)"]


def test_save_replay_buffer_keeps_the_newest_checkpoints_buffer(tmp_path, capsys):
    summary = main(train_args("sac", tmp_path, 600, "--save-replay-buffer"))
    run_dir = tmp_path / "sac" / "Formation6DOF-v0_1"
    names = sorted(p.name for p in run_dir.glob("*replay_buffer*"))
    assert names == ["replay_buffer.pkl", "rl_model_replay_buffer_600_steps.pkl"], names
    assert "rl_model_replay_buffer_400_steps.pkl" not in callbacks.read_manifest(run_dir)["files"]
    assert_run_intact(run_dir)
    # a crash after the checkpoint: the resume takes the checkpoint's own buffer
    (run_dir / FINAL).unlink()
    (run_dir / "replay_buffer.pkl").unlink()
    capsys.readouterr()
    main(resume_args(run_dir, summary["timesteps"] + 100))
    out = capsys.readouterr().out
    assert "rl_model_600_steps.zip at 600 steps" in out and "starts empty" not in out
    assert yaml.safe_load((run_dir / "args.yml").read_text())["save_replay_buffer"] is True
    assert (run_dir / "replay_buffer.pkl").is_file()  # still saved: the run's setting
    # a run from before the flag (no field, no manifest) that has a buffer keeps saving it
    args = yaml.safe_load((run_dir / "args.yml").read_text())
    del args["save_replay_buffer"]
    (run_dir / "args.yml").write_text(yaml.safe_dump(args))
    (run_dir / "manifest.json").unlink()
    capsys.readouterr()
    summary = main(resume_args(run_dir, summary["timesteps"] + 200))
    assert "starts empty" not in capsys.readouterr().out
    assert (run_dir / "replay_buffer.pkl").is_file()
    assert yaml.safe_load((run_dir / "args.yml").read_text())["save_replay_buffer"] is True


def test_tensorboard_log_flag(tmp_path):
    main(train_args("sac", tmp_path / "a", 100, "--eval-freq", "-1", "-tb", ""))
    assert not (tmp_path / "a" / "sac" / "Formation6DOF-v0_1" / "tb").exists()
    main(train_args("sac", tmp_path / "b", 100, "--eval-freq", "-1",
                    "--tensorboard-log", str(tmp_path / "tblogs")))
    assert list((tmp_path / "tblogs" / "sac_Formation6DOF-v0_1_1").glob("events.out.*"))
    assert not (tmp_path / "b" / "sac" / "Formation6DOF-v0_1" / "tb").exists()


# --- one-line refusals, the parser -------------------------------------------------------------
def test_log_folder_that_is_a_file(tmp_path):
    path = tmp_path / "afile"
    path.write_text("")
    for folder in (path, path / "sub"):
        with pytest.raises(SystemExit) as exc:
            main([*train_args("sac", tmp_path, 100), "-f", str(folder)])
        text = str(exc.value)
        assert text.startswith(f"error: -f {folder}: must be a folder") and "\n" not in text


def test_cuda_without_a_gpu_is_refused(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    with pytest.raises(SystemExit) as exc:
        main(train_args("sac", tmp_path, 100, "--device", "cuda"))
    assert "--device cuda: no CUDA GPU is available here" in str(exc.value)
    assert not (tmp_path / "sac").exists()


def test_the_parser_needs_no_torch_and_names_the_command(monkeypatch):
    from agents import ALGOS, train
    from agents import envs as agent_envs

    assert train.ALGO_NAMES == tuple(sorted(ALGOS))
    assert (train.DEFAULT_ENV, train.VEC_ENVS) == (agent_envs.DEFAULT_ENV, agent_envs.VEC_ENVS)
    monkeypatch.setattr(sys, "argv", ["/usr/local/bin/formation-train"])
    assert train.build_parser().prog == "formation-train"
    assert train.command_name() == "formation-train"
    monkeypatch.setattr(sys, "argv", ["train.py"])
    assert train.command_name() == "python train.py"
    parser = train.build_parser()
    assert parser.format_help().startswith("usage: train.py")
    formatter = train._HelpFormatter("train.py")
    for action in parser._actions:  # no option's help gives its default twice
        assert formatter._expand_help(action).count("default") <= 1, action.dest


def test_help_imports_no_torch():
    """``train.py --help`` parses before any torch / SB3 import (0.2-0.3 s instead of 10 s)."""
    code = ("import sys, runpy\n"
            "sys.argv = ['train.py', '--help']\n"
            "try:\n"
            "    runpy.run_path('train.py', run_name='__main__')\n"
            "except SystemExit:\n"
            "    pass\n"
            "heavy = [m for m in ('torch', 'stable_baselines3', 'sb3_contrib')\n"
            "         if m in sys.modules]\n"
            "print('HEAVY', heavy)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert "usage: train.py" in out.stdout and "HEAVY []" in out.stdout, out.stdout + out.stderr
