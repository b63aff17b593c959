"""Shared helpers of the agent tests: running train.py in a subprocess on short episodes."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ENV = "Formation6DOF-v0"
#: Short episodes keep evaluations cheap (the env's time limit is an env kwarg).
SHORT = ["--env-kwargs", "max_episode_steps:100"]


def load_benchmark(name: str):
    """``benchmarks/<name>.py`` as a module (the scripts import their neighbours, e.g.
    machine.py, from their own folder)."""
    folder = str(ROOT / "benchmarks")
    sys.path.insert(0, folder)
    try:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(folder)
    return module


def train_cmd(algo, log_folder, n=300, *extra, params=()):
    return [
        sys.executable, str(ROOT / "train.py"), "--algo", algo, "-n", str(n), "--seed", "0",
        "-f", str(log_folder), "--n-envs", "2", "--eval-freq", "200", "--eval-episodes", "1",
        "--save-freq", "200", "--summary-episodes", "1", "--no-progress", "--verbose", "0",
        *SHORT, "-params", *TINY[algo], *params, *extra,
    ]


#: Small networks and short warm-ups so a few hundred steps exercise training.
TINY = {
    "sac": ["learning_starts:50", "batch_size:32", "buffer_size:10000",
             "policy_kwargs:{net_arch: [16]}"],
    "tqc": ["learning_starts:50", "batch_size:32", "buffer_size:10000",
            "policy_kwargs:{net_arch: [16], n_quantiles: 5}"],
    "td3": ["learning_starts:50", "batch_size:32", "buffer_size:10000",
             "policy_kwargs:{net_arch: [16]}"],
    "ddpg": ["learning_starts:50", "batch_size:32", "buffer_size:10000",
             "policy_kwargs:{net_arch: [16]}"],
    "ppo": ["n_steps:64", "batch_size:64", "n_epochs:2",
            "policy_kwargs:{net_arch: [16], log_std_init: -0.5}"],
    "a2c": ["n_steps:8", "policy_kwargs:{net_arch: [16], log_std_init: -0.5}"],
}


def run(cmd, timeout=1800):  # a hang guard only (cold compiles on a busy machine: minutes)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)


def saved_timesteps(model_zip: Path) -> int:
    """num_timesteps stored in an SB3 model zip (without loading torch)."""
    with zipfile.ZipFile(model_zip) as zf:
        return int(json.loads(zf.read("data"))["num_timesteps"])


@pytest.fixture(scope="session")
def sac_run(tmp_path_factory):
    """One finished SAC run folder (shared by the evaluation tests)."""
    logs = tmp_path_factory.mktemp("logs")
    out = run(train_cmd("sac", logs, 400))
    assert out.returncode == 0, out.stdout + out.stderr
    (run_dir,) = (logs / "sac").iterdir()
    return run_dir


def train_args(algo, log_folder, n=300, *extra, params=()):
    """``train_cmd`` as the argv of an in-process ``agents.train.main`` call."""
    return train_cmd(algo, log_folder, n, *extra, params=params)[2:]


def resume_args(run_dir, total, *extra):
    return ["--resume", str(run_dir), "-n", str(total), "--no-progress", "--verbose", "0",
            "--summary-episodes", "0", *extra]


def assert_run_intact(run_dir: Path) -> None:
    """Every file of a run folder is complete: each zip is a loadable SB3 model zip, each pickle
    unpickles, each YAML file is a mapping, evaluations.npz loads, no temporary file is left."""
    import pickle

    import numpy as np
    import yaml

    from agents.callbacks import is_temp_file
    from agents.train import model_zip_problem

    names = [p.name for p in run_dir.iterdir()]
    assert not [n for n in names if is_temp_file(run_dir / n) or n.endswith(".tmp")], names
    for path in run_dir.glob("*.zip"):
        _, why = model_zip_problem(path)
        assert why is None, (path.name, why)
    for path in run_dir.glob("*.pkl"):
        with open(path, "rb") as f:
            pickle.load(f)
    for path in run_dir.glob("*.yml"):
        assert isinstance(yaml.safe_load(path.read_text()), dict), path.name
    if (run_dir / "evaluations.npz").exists():
        with np.load(run_dir / "evaluations.npz") as data:
            assert len(data["timesteps"]) == len(data["results"])
