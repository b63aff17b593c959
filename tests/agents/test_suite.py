"""benchmarks/suite.py: the cells and their bookkeeping, the seed ranges, the Optuna ledger
(fast), and the whole suite on a tiny budget, killed midway and resumed (slow)."""

from __future__ import annotations

import csv
import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from .conftest import ROOT


@pytest.fixture(scope="module")
def suite():
    spec = importlib.util.spec_from_file_location("benchmark_suite",
                                                  ROOT / "benchmarks" / "suite.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


def test_cells_follow_the_recipes(suite):
    cells, skipped = suite.make_cells(["default", "dock", "goal"], None, [0, 1])
    pairs = {(c.task, c.algo) for c in cells}
    assert {("dock", "sac"), ("goal", "sac"), ("goal", "ppo"), ("default", "ppo")} <= pairs
    assert ("dock", "ppo") not in pairs and not skipped
    assert len(cells) == 2 * len(pairs)
    cells, skipped = suite.make_cells(["dock", "dock_tumbling"], ["ppo", "sac"], [3])
    assert [c.key for c in cells] == ["dock/sac/3", "dock_tumbling/sac/3"]
    assert skipped == ["dock/ppo", "dock_tumbling/ppo"]
    assert suite.Cell.parse("hard/td3/7") == suite.Cell("hard", "td3", 7)


def test_training_seeds_never_meet_the_test_seeds(suite):
    T, span = suite.TEST_SEED, suite.TRAIN_SPAN
    lines = suite.check_seeds([0, 1, T - span], T, 100)
    assert lines[-1] == f"test episodes: env seeds [{T}, {T + 100})"
    assert suite.check_seeds([T + 100], T, 100)  # above the test range: apart too
    for bad in (T - span + 1, T, T + 99, -1, suite.SEED_MAX):
        with pytest.raises(ValueError, match="--seeds"):
            suite.check_seeds([bad], T, 100)
    with pytest.raises(ValueError, match="--test-seed"):
        suite.check_seeds([0], suite.SEED_MAX, 2)
    with pytest.raises(ValueError, match="--episodes"):
        suite.check_seeds([0], T, 0)
    # train.py's own offsets stay inside the span: training envs (session k < MAX_SESSIONS),
    # its evaluations and its final evaluation
    assert 7919 * (suite.MAX_SESSIONS - 1) + 10_000 < span and 20_000 + 10_000 < span


def test_a_private_test_set_names_no_seed(suite, tmp_path):
    public = suite.Settings(tmp_path)
    private = suite.Settings(tmp_path, test_seed=123_456_789)
    assert public.label == "public" and suite.eval_path(tmp_path, "public").name == \
        "evaluation.yml"
    assert private.label.startswith("private-") and "123456789" not in private.label
    assert private.label == suite.Settings(tmp_path, test_seed=123_456_789).label
    assert suite.eval_path(tmp_path, private.label).name == f"evaluation-{private.label}.yml"


def _run_folder(cell_dir, *, summary=None, model=True, args=True):
    run = cell_dir / "train" / "sac" / "Formation6DOF-v0_1"
    run.mkdir(parents=True, exist_ok=True)
    if args:
        (run / "args.yml").write_text("algo: sac\n")
    if model:
        (run / "Formation6DOF-v0.zip").write_bytes(b"zip")
    if summary is not None:
        (run / "summary.yml").write_text(yaml.safe_dump(summary))
    return run


def test_run_state(suite, tmp_path):
    assert suite.run_state(suite.find_run(tmp_path)) == "none"
    run = _run_folder(tmp_path / "a", summary={"interrupted": False, "timesteps": 10})
    assert suite.find_run(tmp_path / "a") == run and suite.run_state(run) == "trained"
    run = _run_folder(tmp_path / "b", summary={"interrupted": True})
    assert suite.run_state(run) == "resumable"
    run = _run_folder(tmp_path / "c", model=False)
    (run / "rl_model_100_steps.zip").write_bytes(b"zip")
    assert suite.run_state(run) == "resumable"
    assert suite.run_state(_run_folder(tmp_path / "d", model=False)) == "broken"


class FakeCommands:
    """Stands in for train.py and agents.evaluate: records the commands, writes their files."""

    def __init__(self, suite):
        self.suite, self.calls = suite, []

    def __call__(self, cmd, log, fd):
        self.calls.append(cmd)
        if "agents.evaluate" in cmd:
            out = Path(cmd[cmd.index("--out") + 1])
            summary = {"success_rate": 0.5, "delta_v": 1.0 + 0.1 * len(self.calls)}
            (out / "evaluation.yml").write_text(yaml.safe_dump({"summary": summary}))
        elif "--resume" in cmd:
            run = Path(cmd[cmd.index("--resume") + 1])
            (run / "summary.yml").write_text("interrupted: false\ntimesteps: 20\n")
        else:
            cell_dir = Path(cmd[cmd.index("-f") + 1]).parent
            _run_folder(cell_dir, summary={"interrupted": False, "timesteps": 10})
        return 0


def test_a_cell_is_resumed_retrained_or_left_alone(suite, tmp_path, monkeypatch):
    fake = FakeCommands(suite)
    monkeypatch.setattr(suite, "_call", fake)
    s = suite.Settings(tmp_path, steps=100, episodes=2)
    cell = suite.Cell("default", "sac", 0)
    folder = suite.cell_dir(tmp_path, cell)
    assert folder == tmp_path / "runs" / "default" / "sac" / "seed0"
    _run_folder(folder, summary={"interrupted": True})  # killed: a model, no finished summary
    result = suite.run_cell(cell, s)
    assert ["--resume" in c for c in fake.calls] == [True, False]
    assert result["success_rate"] == 0.5 and result["timesteps"] == 20
    mtime = suite.eval_path(folder, "public").stat().st_mtime_ns
    assert suite.run_cell(cell, s) == result and len(fake.calls) == 2  # finished: not redone
    assert suite.eval_path(folder, "public").stat().st_mtime_ns == mtime
    other = suite.Cell("dock", "sac", 1)
    broken = _run_folder(suite.cell_dir(tmp_path, other), model=False)  # killed before a model
    (broken / "stale").write_text("x")
    suite.run_cell(other, s)
    train = fake.calls[2]
    assert "--resume" not in train and train[train.index("--seed") + 1] == "1"
    assert train[train.index("-n") + 1] == "100" and not (broken / "stale").exists()
    history = (suite.cell_dir(tmp_path, other) / "history.log").read_text().split("\n")
    assert [line.split()[-2:] for line in history if line][-2:] == [
        ["evaluate", "public"], ["evaluated", "public"]]
    # the leaderboard: one row per task x algo, its seeds and intervals
    md = suite.write_leaderboard(s, [cell, other, suite.Cell("dock", "sac", 2)])
    rows = list(csv.DictReader(md.with_suffix(".csv").open()))
    assert [(r["task"], r["seeds"], r["missing"]) for r in rows] == [("default", "1", "0"),
                                                                     ("dock", "1", "1")]
    assert "| dock | sac | 1 (1 to run) | 0.50 |" in md.read_text()


def test_the_train_command_joins_the_task_and_user_env_kwargs(suite, tmp_path):
    s = suite.Settings(tmp_path, train_args=("--env-kwargs", "max_episode_steps:100"))
    cmd = suite.train_command(suite.Cell("dock_tumbling", "sac", 4), s, tmp_path)
    i = cmd.index("--env-kwargs")
    assert cmd[i + 1:] == ["docking:{target_attitude: tumbling}", "max_episode_steps:100"]
    assert cmd[cmd.index("--env") + 1] == "FormationDock6DOF-v0" and "-n" not in cmd


def test_the_ledger_hands_out_each_cell_once(suite, tmp_path):
    pytest.importorskip("optuna")
    url = f"sqlite:///{tmp_path / 'ledger.db'}"
    s = suite.Settings(tmp_path, steps=100, episodes=2)
    cells = [suite.Cell("default", "sac", k) for k in range(3)]
    a, b = suite.Ledger(url, "suite", s), suite.Ledger(url, "suite", s)  # two workers
    assert a.top_up(cells) == 3 and b.top_up(cells) == 0
    b.study.enqueue_trial({}, user_attrs={"cell": "default/sac/1@public"})  # a racing enqueue
    claimed = []
    while (c := (a if len(claimed) % 2 else b).claim()) is not None:
        claimed.append(c)
    assert sorted(cell.seed for _, cell in claimed) == [0, 1, 2]
    for trial, cell in claimed:
        a.finish(trial, {"success_rate": 0.25 * cell.seed, "delta_v": 1.0})
    assert sorted(b.results()) == ["default/sac/0", "default/sac/1", "default/sac/2"]
    assert a.top_up(cells) == 0 and b.claim() is None
    with pytest.raises(SystemExit, match="runs the settings"):
        suite.Ledger(url, "suite", suite.Settings(tmp_path, steps=200, episodes=2))


def _evaluations(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns
            for p in (root / "runs").glob("*/*/seed*/evaluation.yml")}


def _learning(root: Path) -> bool:
    """Whether a cell without an evaluation has a train.py run in ``model.learn`` (its
    TensorBoard folder appears when learning starts)."""
    return any(not (p.parents[3] / "evaluation.yml").exists()
               for p in (root / "runs").glob("*/*/seed*/train/*/*/tb"))


@pytest.mark.slow
def test_the_suite_resumes_after_a_kill_without_redoing_cells(tmp_path):
    """Two tasks x one algo x two seeds on a tiny budget (30,000 steps: the recipes' 20,000
    steps of warm-up, then a few hundred gradient steps): killed with SIGKILL once the first
    cell is finished and the next one trains (its train.py gets SIGTERM and saves its model),
    run again; the finished cells stay as they were, the killed one is resumed, each cell is
    trained and evaluated exactly once, and the leaderboard is complete."""
    root = tmp_path / "suite"
    cmd = [sys.executable, str(ROOT / "benchmarks" / "suite.py"), "--root", str(root),
           "--tasks", "default", "dock", "--algos", "sac", "--seeds", "0", "1",
           "--steps", "30000", "--episodes", "2", "--jobs", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    first = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    while not (_evaluations(root) and _learning(root)):  # a cell done, the next one learning
        assert first.poll() is None, first.stdout.read()
        assert time.perf_counter() - t0 < 900, "no cell finished in 15 minutes"
        time.sleep(0.1)
    first.send_signal(signal.SIGKILL)
    first.wait()
    first.stdout.close()
    done = _evaluations(root)
    assert 1 <= len(done) < 4
    second = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=1800)
    assert second.returncode == 0, second.stdout + second.stderr
    after = _evaluations(root)
    assert len(after) == 4 and all(after[k] == t for k, t in done.items())
    assert f"{len(done)} of 4 cells finished" in second.stdout
    resumed = 0
    for folder in (root / "runs").glob("*/*/seed*"):
        events = [line.split(maxsplit=4)[-1] for line in
                  (folder / "history.log").read_text().splitlines()]
        assert events.count("evaluated public") == 1, (folder, events)
        assert events.count("trained") == 1, (folder, events)
        resumed += events.count("resume")
    assert resumed == 1
    rows = list(csv.DictReader((root / "leaderboard.csv").open()))
    assert [(r["task"], r["algo"], r["seeds"], r["missing"]) for r in rows] == [
        ("default", "sac", "2", "0"), ("dock", "sac", "2", "0")]
    assert all(r["success_iqm"] != "" and r["delta_v_low"] != "" for r in rows)
    assert (root / "leaderboard.md").is_file() and (root / "leaderboard.png").is_file()
    print(f"suite test: {time.perf_counter() - t0:.0f} s, {len(done)} cell(s) finished "
          "before the kill")
