"""Hyperparameter sweeps (``train.py --optimize``, :mod:`agents.tune`): the search spaces, the
objective, pruning, a tiny study on the default journal storage, two workers on one study, Ctrl-C,
and (``-m slow``) two workers on a real PostgreSQL server started by the test.

Skipped as a whole without the ``tune`` extra (``pip install -c constraints.txt -e ".[tune]"``).
"""

from __future__ import annotations

import os
import shlex
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml

optuna = pytest.importorskip("optuna", reason="the tune extra (optuna) is not installed")

from agents import ALGOS  # noqa: E402
from agents.hyperparams import CONFIG_DIR, load_hyperparams, validate  # noqa: E402
from agents.train import build_parser, prepare  # noqa: E402
from agents.tune import (  # noqa: E402
    TrialReporter,
    fixed_paths,
    load_space,
    objective,
    sample,
)

from .conftest import ENV, ROOT, SHORT, TINY, assert_run_intact, run  # noqa: E402

STUDY = f"sac_{ENV}"
SEARCH_SPACES = sorted(p.stem for p in (CONFIG_DIR / "search").glob("*.yml"))


def sweep_cmd(log_folder, n_trials, *extra, n=400):
    """A sweep of SAC trials of ``n`` steps on short episodes, two evaluations each."""
    return [
        sys.executable, str(ROOT / "train.py"), "--algo", "sac", "--optimize",
        "--n-trials", str(n_trials), "-n", str(n), "--seed", "0", "-f", str(log_folder),
        "--n-envs", "2", "--eval-freq", str(n // 2), "--eval-episodes", "1",
        "--save-freq", "-1", "--summary-episodes", "1", "--no-progress", "--verbose", "0",
        "--n-startup-trials", "1", *SHORT, "-params", *TINY["sac"], *extra,
    ]


def load_trials(storage, study_name=STUDY):
    if "://" not in str(storage):
        from optuna.storages.journal import JournalFileBackend

        storage = optuna.storages.JournalStorage(JournalFileBackend(str(storage)))
    return optuna.load_study(study_name=study_name, storage=storage).trials


def assert_trials_recorded_once(trials, n_total):
    """Trial numbers 0 .. n-1, each finished once, each with its own intact run folder holding
    the trial's seed and sampled values."""
    from optuna.trial import TrialState

    assert sorted(t.number for t in trials) == list(range(n_total))
    assert all(t.state in (TrialState.COMPLETE, TrialState.PRUNED) for t in trials), \
        [(t.number, t.state) for t in trials]
    run_dirs = [Path(t.user_attrs["run_dir"]) for t in trials]
    assert len(set(run_dirs)) == n_total
    for trial, run_dir in zip(trials, run_dirs):
        assert run_dir.name == f"trial_{trial.number}"
        assert_run_intact(run_dir)
        args = yaml.safe_load((run_dir / "args.yml").read_text())
        config = yaml.safe_load((run_dir / "config.yml").read_text())
        assert args["seed"] == trial.number  # study seed 0 + trial number
        assert config == trial.user_attrs["hyperparams"]
        assert config["gamma"] == trial.params["gamma"]
        assert args["env_kwargs"]["reward"]["guidance_max_speed"] == \
            trial.params["env_kwargs.reward.guidance_max_speed"]
        assert not any(key in args for key in ("optimize", "n_trials", "storage"))


# --- the search spaces, the objective, pruning ----------------------------------------------
def test_success_dominates_the_objective_and_return_breaks_ties():
    for n in (1, 5, 20):
        for k in range(1, n + 1):
            assert objective(k / n, -1e9, n) > objective((k - 1) / n, 1e9, n)
        assert objective(0.5, 100.0, n) > objective(0.5, -100.0, n)
    assert 0.0 <= objective(0.0, -1e9, 20) < objective(1.0, -1e9, 20) < 1.05
    assert objective(float("nan"), 0.0, 4) == objective(0.0, 0.0, 4)


@pytest.mark.parametrize("algo", SEARCH_SPACES)
def test_shipped_search_spaces_fit_their_recipes(algo):
    """Ten random draws of each shipped space (its first choices / low ends included) pass the
    trainer's checks on the recipe: the keys exist, the values are in range, the model builds."""
    space = load_space(algo, ENV)
    assert space, f"configs/search/{algo}.yml has no entry for {ENV}"
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    draws = [optuna.trial.FixedTrial({k: next(iter(e["choices"])) if "choices" in e
                                      else e["low"] for k, e in space.items()})]
    draws += [study.ask() for _ in range(10)]
    for trial in draws:
        values = sample(trial, space)
        args = build_parser().parse_args(["--algo", algo, "--seed", "0"])
        plan = prepare(args, sampled=values)
        for key, value in values.items():
            node = {**plan["hp"], "env_kwargs": plan["args"].env_kwargs}
            for part in key.split("."):
                node = node[part]
            assert node == value, key


def test_categorical_mappings_ranges_and_fixed_entries(tmp_path):
    path = tmp_path / "space.yml"
    path.write_text(yaml.safe_dump({"default": {
        "policy_kwargs.net_arch": {"choices": {"small": [8], "big": [32, 32]}},
        "n_steps": {"low": 1, "high": 9, "step": 2},
        "learning_rate": {"low": 1e-4, "high": 1e-2, "log": True},
        "env_kwargs.reward.guidance_max_speed": {"low": 0.1, "high": 0.3},
    }}))
    space = load_space("sac", ENV, path)
    values = sample(optuna.trial.FixedTrial({
        "policy_kwargs.net_arch": "big", "n_steps": 5, "learning_rate": 1e-3,
        "env_kwargs.reward.guidance_max_speed": 0.2}), space)
    assert values["policy_kwargs.net_arch"] == [32, 32]
    assert isinstance(values["n_steps"], int) and values["n_steps"] == 5
    args = build_parser().parse_args(["-params", "policy_kwargs:{net_arch: [4]}",
                                      "--env-kwargs", "reward:{guidance_max_speed: 0.25}"])
    assert sorted(fixed_paths(space, args)) == ["env_kwargs.reward.guidance_max_speed",
                                                "policy_kwargs.net_arch"]


@pytest.mark.parametrize("entry, message", [
    ({"choices": []}, "non-empty"),
    ({"choices": [[64], [128]]}, "name list values in a mapping"),
    ({"low": 3, "high": 1}, "low < high"),
    ({"low": 0.0, "high": 1.0, "log": True}, "log range needs low > 0"),
    ({"low": 0.1, "high": 1.0, "scale": 2}, "must be a mapping of"),
    (0.5, "must be a mapping of"),
])
def test_bad_search_space_entries_name_the_file_and_entry(tmp_path, entry, message):
    path = tmp_path / "space.yml"
    path.write_text(yaml.safe_dump({ENV: {"gamma": entry}}))
    with pytest.raises(ValueError, match=message) as err:
        load_space("sac", ENV, path)
    assert f"{path}: gamma" in str(err.value)


class _FakeTrial:
    number = 7

    def __init__(self, prune_after):
        self.reports, self.prune_after = [], prune_after

    def report(self, value, step):
        self.reports.append((step, value))

    def should_prune(self):
        return len(self.reports) >= self.prune_after


class _FakeEval:
    n_eval_episodes = 4

    def __init__(self):
        self.evaluations_timesteps, self.results = [], []

    def ranking(self, k):
        success, mean_return = self.results[k]
        return success, (success, mean_return)


def test_trial_reporter_reports_each_evaluation_once_and_prunes():
    trial, eval_cb = _FakeTrial(prune_after=2), _FakeEval()
    reporter = TrialReporter(trial, eval_cb)
    reporter.num_timesteps = 100
    assert reporter._on_step() and trial.reports == []  # no evaluation yet
    eval_cb.evaluations_timesteps.append(100)
    eval_cb.results.append((0.25, -50.0))
    assert reporter._on_step() and reporter._on_step()  # reported once
    assert trial.reports == [(100, objective(0.25, -50.0, 4))]
    reporter.num_timesteps = 200
    eval_cb.evaluations_timesteps.append(200)
    eval_cb.results.append((0.5, 10.0))
    assert reporter._on_step() is False
    assert reporter.pruned and "pruned (trial 7" in reporter.stop_reason
    assert trial.reports[-1] == (200, objective(0.5, 10.0, 4))


def test_sweep_flags_are_checked_before_anything_is_written(tmp_path):
    for flags, message in ((["--n-trials", "0"], "--n-trials must be"),
                           (["--trial-minutes", "-1"], "--trial-minutes must be"),
                           (["--resume", str(tmp_path)], "cannot be used with --resume"),
                           (["--study-name", "../../../../x"], "--study-name must be")):
        out = run(sweep_cmd(tmp_path, 1, *flags))
        assert out.returncode != 0 and message in out.stderr, out.stderr[-2000:]
    bad = tmp_path / "bad.yml"
    bad.write_text(yaml.safe_dump({ENV: {"no_such_key": {"choices": [1, 2]}}}))
    out = run(sweep_cmd(tmp_path, 1, "--search-space", str(bad)))
    assert out.returncode != 0 and "unknown hyperparameter 'no_such_key'" in out.stderr
    assert not (tmp_path / "sac").exists()


@pytest.mark.parametrize("name", ["../../../../x", "..", "a/b", "/abs", ".hidden", "a..b", "",
                                  "x" * 101, "a b"])
def test_study_names_that_are_paths_are_refused(name):
    from agents.tune import check_study_name

    with pytest.raises(ValueError, match="--study-name must be"):
        check_study_name(name)


def test_safe_study_names_pass():
    from agents.tune import check_study_name

    for name in ("sac_Formation6DOF-v0", "a", "run.2", "A-b_c.d"):
        check_study_name(name)


def test_a_sweep_whose_every_trial_failed_exits_non_zero(tmp_path):
    """No evaluation at all (--eval-freq -1, --summary-episodes 0): each trial fails; the
    worker says so in one line and exits 1."""
    out = run(sweep_cmd(tmp_path, 2, "--eval-freq", "-1", "--summary-episodes", "0", n=100))
    assert out.returncode == 1, out.stdout[-3000:] + out.stderr[-3000:]
    (line,) = [x for x in out.stderr.splitlines() if x.startswith("error: ")]
    assert f"study '{STUDY}': all 2 trial(s) of this worker failed (trial 1: no evaluation" \
        in line  # (Optuna's own log of each failed trial comes before it)


# --- studies ---------------------------------------------------------------------------------
def test_tiny_study_on_the_default_storage_writes_a_best_recipe_that_reproduces(tmp_path):
    out = run(sweep_cmd(tmp_path, 3, "--sampler-seed", "0"))
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    study_dir = tmp_path / "sac" / STUDY
    trials = load_trials(study_dir / "optuna.journal")
    assert_trials_recorded_once(trials, 3)
    assert "search space: policy_kwargs.net_arch is fixed" in out.stdout
    assert all("policy_kwargs.net_arch" not in t.params for t in trials)

    finished = [t for t in trials if t.value is not None]
    best = max(finished, key=lambda t: t.value)
    recipe = study_dir / "best_sac.yml"
    hp = load_hyperparams("sac", ENV, path=recipe)
    validate(hp, "sac", ALGOS["sac"], str(recipe))
    assert hp == best.user_attrs["hyperparams"]
    assert hp["env_kwargs"]["actuators"]["action_exponent"] == \
        best.params["env_kwargs.actuators.action_exponent"]
    (command,) = [line.split("reproduce: ", 1)[1] for line in out.stdout.splitlines()
                  if line.strip().startswith("reproduce: ")]
    assert f"-conf {recipe}" in command and f"--seed {best.number}" in command

    import numpy as np

    rerun = run([sys.executable, *shlex.split(command)[1:], "-f", str(tmp_path / "rerun"),
                 "--no-progress", "--verbose", "0"])
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    with np.load(Path(best.user_attrs["run_dir"]) / "evaluations.npz") as a, \
            np.load(tmp_path / "rerun" / "sac" / f"{ENV}_1" / "evaluations.npz") as b:
        assert np.array_equal(a["results"], b["results"])  # same seed: the same trial


def _two_workers(log_folder, *storage, n_trials=2):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    workers = [subprocess.Popen(sweep_cmd(log_folder, n_trials, *storage), cwd=ROOT, env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for _ in range(2)]
    outs = [w.communicate(timeout=1800) for w in workers]
    for worker, (stdout, stderr) in zip(workers, outs):
        assert worker.returncode == 0, stdout[-3000:] + stderr[-3000:]
    return outs


def test_two_workers_share_one_study_and_record_every_trial_once(tmp_path):
    outs = _two_workers(tmp_path)
    study_dir = tmp_path / "sac" / STUDY
    assert_trials_recorded_once(load_trials(study_dir / "optuna.journal"), 4)
    assert all("best of study" in stdout for stdout, _ in outs)
    assert (study_dir / "best_sac.yml").is_file()


def test_ctrl_c_ends_the_study_after_saving_the_current_trial(tmp_path):
    from optuna.trial import TrialState

    cmd = sweep_cmd(tmp_path, 3)
    cmd = [cmd[0], str(ROOT / "tests" / "agents" / "signal_at_step.py"), "250", "SIGINT", "1",
           "--", *cmd[2:]]
    out = run(cmd)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    study_dir = tmp_path / "sac" / STUDY
    (trial,) = load_trials(study_dir / "optuna.journal")  # no trial after the interrupted one
    assert trial.state == TrialState.FAIL
    run_dir = study_dir / "trial_0"
    assert_run_intact(run_dir)
    summary = yaml.safe_load((run_dir / "summary.yml").read_text())
    assert summary["stopped_by"] == "interrupted (Ctrl-C)"
    assert 250 <= summary["timesteps"] < 400
    assert "no completed trial yet" in out.stdout


# --- slow: two workers on a PostgreSQL server started here ----------------------------------
def _pg_bin() -> Path | None:
    found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    if not found and shutil.which("apt-get") and os.geteuid() == 0:
        subprocess.run(["apt-get", "install", "-y", "-q", "postgresql"], capture_output=True,
                       timeout=900, env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
        found = sorted(Path("/usr/lib/postgresql").glob("*/bin/initdb"))
    if found:
        return found[-1].parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def postgres_url():
    """A PostgreSQL server of its own on localhost (initdb into a temporary folder, trust
    authentication; as the ``postgres`` user when the tests run as root, which PostgreSQL
    refuses), torn down afterwards."""
    pytest.importorskip("psycopg", reason="the tune extra's PostgreSQL driver is not installed")
    bindir = _pg_bin()
    if bindir is None:
        pytest.skip("no PostgreSQL server binaries (initdb) and apt-get install postgresql "
                    "was not possible here")
    prefix: list[str] = []
    root = Path(tempfile.mkdtemp(prefix="formation-pg-"))
    if os.geteuid() == 0:
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no 'postgres' user to run the server")
        os.chown(root, user.pw_uid, user.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    data, port = root / "data", _free_port()
    try:
        init = subprocess.run([*prefix, str(bindir / "initdb"), "-D", str(data), "-A", "trust",
                               "-U", "optuna"], capture_output=True, text=True, timeout=120)
        if init.returncode != 0:
            pytest.skip(f"initdb failed: {init.stderr[-500:]}")
        start = subprocess.run(
            [*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-l", str(root / "log"), "-w",
             "-o", f"-p {port} -k {root} -c listen_addresses=127.0.0.1", "start"],
            capture_output=True, text=True, timeout=120)
        if start.returncode != 0:
            pytest.skip(f"the PostgreSQL server did not start: {start.stderr[-500:]}")
        subprocess.run([*prefix, str(bindir / "createdb"), "-h", "127.0.0.1", "-p", str(port),
                        "-U", "optuna", "optuna"], check=True, capture_output=True, timeout=60)
        yield f"postgresql+psycopg://optuna@127.0.0.1:{port}/optuna"
    finally:
        if (data / "postmaster.pid").exists():
            subprocess.run([*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-m", "fast",
                            "-w", "stop"], capture_output=True, timeout=120)
        shutil.rmtree(root, ignore_errors=True)


@pytest.mark.slow
def test_two_workers_on_a_postgresql_study(tmp_path, postgres_url):
    _two_workers(tmp_path, "--storage", postgres_url)
    trials = load_trials(postgres_url)
    assert_trials_recorded_once(trials, 4)
    assert (tmp_path / "sac" / STUDY / "best_sac.yml").is_file()
    assert not (tmp_path / "sac" / STUDY / "optuna.journal").exists()
