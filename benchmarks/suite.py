"""The benchmark suite: every task x algorithm x seed, trained and evaluated on held-out test
episodes, one leaderboard. ``python benchmarks/suite.py``

A *cell* is one ``(task, algo, seed)``: ``train.py --algo A --env ENV --seed S`` with the
shipped recipe (``configs/<algo>.yml``, the README's stopping rule; ``--steps`` overrides the
step budget, ``--train-args`` adds flags), then ``python -m agents.evaluate`` of its best model
on ``--episodes`` test episodes. Tasks (:data:`TASKS`): ``default``, ``hard``, ``realistic``
(named scenarios of Formation6DOF-v0), ``goal`` (FormationGoal6DOF-v0), ``multi``
(FormationMulti6DOF-v0), ``dock`` and ``dock_tumbling`` (FormationDock6DOF-v0, held and tumbling
target). A task's algorithms are those whose recipe file has a block for its env id.

**Files.** Each cell has one deterministic folder ``<root>/runs/<task>/<algo>/seed<S>/``:
``train/`` (train.py's ``-f``; the run folder is ``train/<algo>/<env>_1``), ``train.log`` and
``eval.log`` (the commands' output), ``history.log`` (one line per training, resume and
evaluation started or finished) and ``evaluation.yml`` (``evaluation-<test set>.yml`` for a
private test set), moved into place only once the evaluation is complete. ``<root>/suite.yml``
records the settings (budget, episodes, train args); a rerun with other settings is refused.

**Resuming.** A cell is finished when its evaluation file exists: it is never redone. Any other
cell is resumed: a finished training is only evaluated; a run folder with a model or checkpoint
and no finished ``summary.yml`` (killed, or stopped by a signal) is continued with
``train.py --resume``; a run folder without a model is removed and trained again. If the suite
is killed, its training processes get SIGTERM (Linux: ``PR_SET_PDEATHSIG``), which makes
train.py save the model; they keep the cell's lock until they are gone, and a rerun waits for it.

**Seeds.** train.py seeds run S's training envs ``S + 7919 k + i`` (session k, env i), its
evaluations ``S + 10000 + k + i`` and its final evaluation ``S + 20000 + i`` (off here): all
inside ``[S, S + TRAIN_SPAN)`` for fewer than :data:`MAX_SESSIONS` sessions and 10,000 envs.
The test episodes have env seeds ``[test_seed, test_seed + episodes)`` (default
:data:`TEST_SEED`); training seeds whose range meets them are refused, so the test set is
disjoint from every seed training and its evaluations use, by construction. A *private* test
set is ``--test-seed SECRET``: its seed is printed and written nowhere (its name is
``private-`` and 8 hex digits of a slow PBKDF2 hash of it), its files and leaderboard are
``evaluation-private-XXXXXXXX.yml`` and ``leaderboard-private-XXXXXXXX.*``.

**Pool and ledger.** ``--jobs N`` runs N cells at a time (threads, each running one train.py or
evaluation process). ``--storage URL`` (an Optuna RDB URL: ``sqlite:///suite.db`` on one
machine or a shared file system, ``postgresql+psycopg://user@host/db`` across machines) makes
an Optuna study (``--study-name``, default ``suite``) the job ledger: every cell is enqueued as
a waiting trial (``enqueue_trial``, the cell in its user attributes) and each worker claims
the next one with ``study.ask()`` (the storage moves a trial from WAITING to RUNNING in one
transaction, so two workers never claim the same trial), sends heartbeats while it works, and
``tell``s the result (the success rate; the per-seed metrics in the trial's user attribute
``result``). A worker that dies stops beating: after the grace period the next worker marks
its trial failed (``fail_stale_trials``) and enqueues the cell again. Any worker's
``--report --storage URL`` builds the leaderboard from the ledger, so run folders may stay on
the machines that trained them.

**Leaderboard.** ``<root>/leaderboard.{md,csv}`` (one row per task x algo: the seeds, the IQM
over seeds of the test success rate and of delta-v with 95 % stratified-bootstrap intervals,
the per-seed values; per algorithm the IQM over all its tasks), ``leaderboard.png`` (the IQM
success per task with its interval) and ``profiles.png`` (performance profiles over seeds and
tasks), with :mod:`agents.stats`. ``--report`` only rebuilds them.

Examples::

    python benchmarks/suite.py --root logs/suite --jobs 2
    python benchmarks/suite.py --tasks default dock --algos sac --seeds 0 1 --steps 3000
    python benchmarks/suite.py --root logs/suite --storage sqlite:///logs/suite.db --jobs 2
    python benchmarks/suite.py --root logs/suite --report
"""

from __future__ import annotations

import argparse
import csv
import datetime
import fcntl
import hashlib
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agents.train_args import ALGO_NAMES, SEED_MAX, HelpFormatter  # noqa: E402


class Task(NamedTuple):
    env: str
    env_kwargs: tuple[str, ...] = ()  # train.py --env-kwargs KEY:VALUE pairs
    scenario: str | None = None       # the recipe block <env>@<scenario>, where there is one


TASKS = {
    "default": Task("Formation6DOF-v0"),
    "hard": Task("Formation6DOF-v0", ("scenario:hard",), "hard"),
    "realistic": Task("Formation6DOF-v0", ("scenario:realistic",), "realistic"),
    "goal": Task("FormationGoal6DOF-v0"),
    "multi": Task("FormationMulti6DOF-v0"),
    "dock": Task("FormationDock6DOF-v0"),
    "dock_tumbling": Task("FormationDock6DOF-v0", ("docking:{target_attitude: tumbling}",)),
}
#: The first seed of the public test episodes.
TEST_SEED = 1_000_000_000
#: train.py's env seeds for run seed S lie in [S, S + TRAIN_SPAN) (see the module docstring).
TRAIN_SPAN = 1_000_000
#: Training sessions of a cell (the first and its resumes) that stay inside TRAIN_SPAN.
MAX_SESSIONS = 100
#: Ledger heartbeats [s]; a trial silent for GRACE seconds is failed and its cell enqueued again.
HEARTBEAT, GRACE = 30, 120
#: Set on Ctrl-C: no new cell starts.
STOP = threading.Event()


class Cell(NamedTuple):
    task: str
    algo: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.task}/{self.algo}/{self.seed}"

    @classmethod
    def parse(cls, key: str) -> Cell:
        task, algo, seed = key.split("/")
        return cls(task, algo, int(seed))


@dataclass(frozen=True)
class Settings:
    """What every cell of a suite folder shares (``suite.yml``) and its test set."""

    root: Path
    steps: int | None = None
    episodes: int = 100
    train_args: tuple[str, ...] = ()
    test_seed: int = TEST_SEED
    floor: bool = False

    @cached_property
    def label(self) -> str:
        """``public``, or ``private-XXXXXXXX`` (a slow hash of the seed: not reversible in
        practice, unlike a plain hash of a 31-bit number)."""
        if self.test_seed == TEST_SEED:
            return "public"
        digest = hashlib.pbkdf2_hmac("sha256", str(self.test_seed).encode(),
                                     b"formation-suite", 200_000)
        return "private-" + digest.hex()[:8]

    def recorded(self) -> dict:
        return {"steps": self.steps, "episodes": self.episodes,
                "train_args": list(self.train_args), "floor": self.floor}


# --- cells and seeds ----------------------------------------------------------------------------
def recipe_algos(task: str, config_dir: Path = ROOT / "configs") -> list[str]:
    """The algorithms whose recipe file has a block for the task's env id (or scenario)."""
    t = TASKS[task]
    names = {t.env} | ({f"{t.env}@{t.scenario}"} if t.scenario else set())
    out = []
    for algo in ALGO_NAMES:
        path = config_dir / f"{algo}.yml"
        if path.is_file() and names & set(yaml.safe_load(path.read_text()) or {}):
            out.append(algo)
    return out


def make_cells(tasks, algos, seeds) -> tuple[list[Cell], list[str]]:
    """The cells (task-major order) and the (task, algo) pairs skipped for want of a recipe."""
    cells, skipped = [], []
    for task in tasks:
        have = recipe_algos(task)
        for algo in algos or have:
            if algo not in have:
                skipped.append(f"{task}/{algo}")
                continue
            cells += [Cell(task, algo, int(s)) for s in seeds]
    return cells, skipped


def check_seeds(seeds, test_seed: int, episodes: int) -> list[str]:
    """``ValueError`` for a training seed whose range [S, S + TRAIN_SPAN) meets the test
    range [test_seed, test_seed + episodes) or leaves [0, SEED_MAX]; else the ranges as
    lines to print."""
    if not (isinstance(episodes, int) and episodes >= 1):
        raise ValueError(f"--episodes must be an integer >= 1, got {episodes!r}")
    lo, hi = test_seed, test_seed + episodes
    if lo < 0 or hi - 1 > SEED_MAX:
        raise ValueError(f"--test-seed: the test seeds [{lo}, {hi}) must lie in [0, {SEED_MAX}]")
    for s in seeds:
        if not 0 <= s <= SEED_MAX - TRAIN_SPAN:
            raise ValueError(f"--seeds: {s} is not in [0, {SEED_MAX - TRAIN_SPAN}]")
        if s < hi and lo < s + TRAIN_SPAN:
            raise ValueError(f"--seeds: seed {s} trains on env seeds [{s}, {s + TRAIN_SPAN}), "
                             f"which meet the test seeds [{lo}, {hi}): pick seeds below "
                             f"{max(lo - TRAIN_SPAN + 1, 0)} or from {hi} on")
    spans = ", ".join(f"[{s}, {s + TRAIN_SPAN})" for s in sorted(set(seeds)))
    return [f"training and train.py's evaluations: env seeds {spans or '-'}",
            f"test episodes: env seeds [{lo}, {hi})"]


def cell_dir(root: Path, cell: Cell) -> Path:
    return Path(root) / "runs" / cell.task / cell.algo / f"seed{cell.seed}"


def eval_path(folder: Path, label: str) -> Path:
    return folder / ("evaluation.yml" if label == "public" else f"evaluation-{label}.yml")


def find_run(folder: Path) -> Path | None:
    """The cell's train.py run folder (``train/<algo>/<env>_<k>``), or None."""
    runs = sorted(p for p in (folder / "train").glob("*/*") if p.is_dir())
    return runs[-1] if runs else None


def run_state(run: Path | None) -> str:
    """``none`` (no run folder), ``trained`` (a ``summary.yml`` of a session that was not
    interrupted), ``resumable`` (a final model or checkpoint) or ``broken``."""
    if run is None:
        return "none"
    summary = run / "summary.yml"
    if summary.is_file():
        try:
            if not (yaml.safe_load(summary.read_text()) or {}).get("interrupted", True):
                return "trained"
        except yaml.YAMLError:
            pass
    final = run / (run.name.rsplit("_", 1)[0] + ".zip")  # <env>_<k>/<env>.zip
    if (run / "args.yml").is_file() and (final.is_file() or any(run.glob("rl_model_*.zip"))):
        return "resumable"
    return "broken"


# --- running a cell -----------------------------------------------------------------------------
#: Run as ``python -c CODE PARENT_PID CMD...``: the command gets SIGTERM when the suite dies.
_PDEATH = ("import ctypes, os, signal, sys\n"
           "ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)\n"
           "if os.getppid() != int(sys.argv[1]):\n    sys.exit(143)\n"
           "os.execv(sys.argv[2], sys.argv[2:])\n")


def _call(cmd: list[str], log: Path, keep_fd: int) -> int:
    """Run ``cmd`` in the checkout (output appended to ``log``), inheriting the cell lock."""
    if sys.platform.startswith("linux"):
        cmd = [sys.executable, "-c", _PDEATH, str(os.getpid()), *cmd]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with open(log, "a") as f:
        f.write(f"\n$ {' '.join(cmd[4:] if cmd[1] == '-c' else cmd)}\n")
        f.flush()
        return subprocess.run(cmd, cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT,
                              pass_fds=(keep_fd,)).returncode


def _history(folder: Path, event: str) -> None:
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    with open(folder / "history.log", "a") as f:
        f.write(f"{stamp} {socket.gethostname()} pid {os.getpid()} {event}\n")


@contextmanager
def cell_lock(folder: Path):
    """Hold ``<cell>/.cell.lock`` (waiting for another process that holds it); yields its fd."""
    fd = os.open(folder / ".cell.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            print(f"  {folder}: busy (another process), waiting", flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield fd
    finally:
        os.close(fd)


def with_env_kwargs(train_args, pairs) -> list[str]:
    """``train_args`` with ``pairs`` joined to its ``--env-kwargs`` (train.py takes the last
    one only), or a new ``--env-kwargs`` when there is none."""
    args = list(train_args)
    if not pairs:
        return args
    if "--env-kwargs" not in args:
        return [*args, "--env-kwargs", *pairs]
    i = args.index("--env-kwargs")
    return [*args[:i + 1], *pairs, *args[i + 1:]]


def train_command(cell: Cell, s: Settings, folder: Path) -> list[str]:
    task = TASKS[cell.task]
    cmd = [sys.executable, str(ROOT / "train.py"), "--algo", cell.algo, "--env", task.env,
           "--seed", str(cell.seed), "-f", str(folder / "train"), "--threads", "1",
           "--summary-episodes", "0", "--no-progress", "--verbose", "0"]
    cmd += ["-n", str(s.steps)] if s.steps else []
    return cmd + with_env_kwargs(s.train_args, task.env_kwargs)


def train_cell(cell: Cell, s: Settings, folder: Path, fd: int) -> Path:
    """The cell's trained run folder: resumed, trained, or as it is."""
    run = find_run(folder)
    state = run_state(run)
    if state == "resumable":
        sessions = 1 + len(list(run.glob("resume*.monitor.csv")))
        if sessions >= MAX_SESSIONS:
            raise RuntimeError(f"{run}: {sessions} sessions; more would leave the seed range")
        _history(folder, "resume")
        cmd = [sys.executable, str(ROOT / "train.py"), "--resume", str(run), "--threads", "1",
               "--summary-episodes", "0", "--no-progress", "--verbose", "0"]
        if _call(cmd, folder / "train.log", fd) == 0 and run_state(run) == "trained":
            _history(folder, "trained")
            return run
        if STOP.is_set():
            raise KeyboardInterrupt
        print(f"  {cell.key}: the resume failed (see {folder / 'train.log'}); training again",
              flush=True)
        state = "broken"
    if state == "trained":
        return run
    shutil.rmtree(folder / "train", ignore_errors=True)
    _history(folder, "train")
    rc = _call(train_command(cell, s, folder), folder / "train.log", fd)
    run = find_run(folder)
    if rc != 0 or run_state(run) != "trained":
        if STOP.is_set():
            raise KeyboardInterrupt
        raise RuntimeError(f"{cell.key}: train.py ended with status {rc} "
                           f"(see {folder / 'train.log'})")
    _history(folder, "trained")
    return run


def evaluate_cell(cell: Cell, s: Settings, folder: Path, run: Path, fd: int) -> None:
    """Evaluate the run's best model on the test episodes; the file appears only when done."""
    out = folder / f".eval-{s.label}"
    out.mkdir(exist_ok=True)
    (out / "evaluation.yml").unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "agents.evaluate", str(run), "-n", str(s.episodes),
           "--seed", str(s.test_seed), "--out", str(out), "--no-plots",
           *([] if s.floor else ["--no-floor"])]
    _history(folder, f"evaluate {s.label}")
    rc = _call(cmd, folder / "eval.log", fd)
    if rc != 0 or not (out / "evaluation.yml").is_file():
        if STOP.is_set():
            raise KeyboardInterrupt
        raise RuntimeError(f"{cell.key}: the evaluation ended with status {rc} "
                           f"(see {folder / 'eval.log'})")
    os.replace(out / "evaluation.yml", eval_path(folder, s.label))
    _history(folder, f"evaluated {s.label}")


def read_result(folder: Path, label: str) -> dict:
    """The numbers of a finished cell that the leaderboard uses."""
    summary = (yaml.safe_load(eval_path(folder, label).read_text()) or {})["summary"]
    out = {k: summary.get(k) for k in ("success_rate", "success_rate_low", "success_rate_high",
                                       "delta_v", "final_position_error_median",
                                       "final_attitude_error_median", "delta_v_floor_ratio",
                                       "episodes")}
    run = find_run(folder)
    train = (run / "summary.yml") if run else None
    if train is not None and train.is_file():
        t = yaml.safe_load(train.read_text()) or {}
        out.update(timesteps=t.get("timesteps"), stopped_by=t.get("stopped_by"))
    return out


def run_cell(cell: Cell, s: Settings) -> dict | None:
    """Train (or resume) and evaluate one cell unless it is finished; its result (None when
    the suite is stopping)."""
    folder = cell_dir(s.root, cell)
    folder.mkdir(parents=True, exist_ok=True)
    with cell_lock(folder) as fd:
        if not eval_path(folder, s.label).is_file():
            if STOP.is_set():
                return None
            t0 = time.perf_counter()
            run = train_cell(cell, s, folder, fd)
            evaluate_cell(cell, s, folder, run, fd)
            print(f"  {cell.key}: done in {time.perf_counter() - t0:.0f} s", flush=True)
        return read_result(folder, s.label)


# --- the local pool -------------------------------------------------------------------------------
def run_pool(cells: list[Cell], s: Settings, jobs: int) -> list[str]:
    """Run the unfinished cells, ``jobs`` at a time; the keys of the cells that failed."""
    todo = [c for c in cells if not eval_path(cell_dir(s.root, c), s.label).is_file()]
    print(f"{len(cells) - len(todo)} of {len(cells)} cells finished; {len(todo)} to run, "
          f"{jobs} at a time", flush=True)
    failed = []
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(run_cell, c, s): c for c in todo}
        try:
            for f in as_completed(futures):
                if f.exception() is not None:
                    failed.append(futures[f].key)
                    print(f"  {futures[f].key}: FAILED: {f.exception()}", flush=True)
        except KeyboardInterrupt:
            STOP.set()
            for f in futures:
                f.cancel()
            raise
    return failed


# --- the Optuna ledger ---------------------------------------------------------------------------
@contextmanager
def _quiet():
    """Without Optuna's notes on heartbeats (experimental; "supposed to be used with
    Study.optimize": here they serve ask and tell)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Hh]eartbeat")
        warnings.filterwarnings("ignore", message=".*fail_stale_trials")
        yield


class Ledger:
    """An Optuna study in an RDB storage as the job ledger of several workers (module
    docstring): one trial per cell, claimed with ``ask()``, finished with ``tell()``."""

    def __init__(self, url: str, study_name: str, settings: Settings):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.optuna, self.label = optuna, settings.label
        with _quiet():
            self.storage = optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT,
                                                      grace_period=GRACE)
        self.study = optuna.create_study(storage=self.storage, study_name=study_name,
                                         direction="maximize", load_if_exists=True)
        mine = settings.recorded()
        theirs = self.study.user_attrs.get("settings")
        if theirs is None:
            self.study.set_user_attr("settings", mine)
        elif theirs != mine:
            raise SystemExit(f"error: study {study_name!r} runs the settings {theirs}, "
                             f"not {mine}")
        self.lock = threading.Lock()

    def _key(self, cell: Cell) -> str:
        return f"{cell.key}@{self.label}"

    def top_up(self, cells: list[Cell]) -> int:
        """Fail the trials of dead workers, then enqueue every cell with no waiting, running
        or complete trial; how many were enqueued."""
        S = self.optuna.trial.TrialState
        with _quiet():
            self.optuna.storages.fail_stale_trials(self.study)
        live = {t.user_attrs.get("cell") for t in self.study.get_trials(
            deepcopy=False, states=(S.WAITING, S.RUNNING, S.COMPLETE))}
        new = [self._key(c) for c in cells if self._key(c) not in live]
        for key in new:
            self.study.enqueue_trial({}, user_attrs={"cell": key})
        return len(new)

    def claim(self):
        """``(trial, cell)`` of the next waiting cell, or None when none waits."""
        S = self.optuna.trial.TrialState
        with self.lock:
            while self.study.get_trials(deepcopy=False, states=(S.WAITING,)):
                with _quiet():
                    trial = self.study.ask()
                key = trial.user_attrs.get("cell")
                if key is None:  # another worker took the last waiting trial first
                    self.study.tell(trial, state=S.FAIL)
                    return None
                self.storage.record_heartbeat(trial._trial_id)
                if self._duplicate(trial, key):
                    continue
                trial.set_user_attr("host", f"{socket.gethostname()} pid {os.getpid()}")
                return trial, Cell.parse(key.split("@")[0])
        return None

    def _duplicate(self, trial, key: str) -> bool:
        """Drop ``trial`` when another trial of its cell is complete or running with a lower
        number (workers that enqueued the same cell at once)."""
        S = self.optuna.trial.TrialState
        for t in self.study.get_trials(deepcopy=False, states=(S.COMPLETE, S.RUNNING)):
            if t.user_attrs.get("cell") == key and t.number != trial.number and (
                    t.state == S.COMPLETE or t.number < trial.number):
                trial.set_user_attr("dropped", f"duplicate of trial {t.number}")
                self.study.tell(trial, state=S.FAIL)
                return True
        return False

    @contextmanager
    def heartbeat(self, trial):
        done = threading.Event()

        def beat():
            while not done.wait(HEARTBEAT):
                self.storage.record_heartbeat(trial._trial_id)

        thread = threading.Thread(target=beat, daemon=True)
        thread.start()
        try:
            yield
        finally:
            done.set()
            thread.join()

    def finish(self, trial, result: dict | None, error: str | None = None) -> None:
        S = self.optuna.trial.TrialState
        if result is None:
            trial.set_user_attr("error", error or "stopped")
            self.study.tell(trial, state=S.FAIL)
            return
        trial.set_user_attr("result", _plain(result))
        self.study.tell(trial, float(result.get("success_rate") or 0.0))

    def results(self) -> dict[str, dict]:
        """``{cell key: result}`` of the complete trials of this test set."""
        S = self.optuna.trial.TrialState
        out = {}
        for t in self.study.get_trials(deepcopy=False, states=(S.COMPLETE,)):
            key = t.user_attrs.get("cell", "")
            if key.endswith(f"@{self.label}") and "result" in t.user_attrs:
                out[key.split("@")[0]] = t.user_attrs["result"]
        return out


def run_ledger(cells: list[Cell], s: Settings, ledger: Ledger, jobs: int) -> list[str]:
    """``jobs`` threads claim cells from the ledger until none waits; the failed keys."""
    print(f"ledger: {ledger.top_up(cells)} cell(s) enqueued", flush=True)
    failed = []

    def worker():
        while not STOP.is_set() and (claimed := ledger.claim()) is not None:
            trial, cell = claimed
            result, error = None, None
            try:
                with ledger.heartbeat(trial):
                    result = run_cell(cell, s)
            except Exception as err:  # the cell failed: say so, go on with the next one
                error = f"{type(err).__name__}: {err}"
                failed.append(cell.key)
                print(f"  {cell.key}: FAILED: {error}", flush=True)
            except BaseException:
                ledger.finish(trial, None, "interrupted")
                raise
            ledger.finish(trial, result, error)

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = [pool.submit(worker) for _ in range(max(1, jobs))]
        try:
            for f in as_completed(futures):
                f.result()
        except KeyboardInterrupt:
            STOP.set()
            raise
    return failed


# --- the leaderboard ------------------------------------------------------------------------------
def collect(root: Path, label: str, ledger: Ledger | None = None) -> dict[str, dict]:
    """``{cell key: result}``: the ledger's results, then the finished cells under ``root``."""
    out = dict(ledger.results()) if ledger is not None else {}
    name = eval_path(Path("."), label).name
    for path in sorted((Path(root) / "runs").glob(f"*/*/seed*/{name}")):
        seed = path.parent.name.removeprefix("seed")
        if path.parent.parent.parent.name in TASKS and seed.isdigit():
            key = Cell(path.parent.parent.parent.name, path.parent.parent.name, int(seed)).key
            out[key] = read_result(path.parent, label)
    return out


def _estimate(values):
    """``[IQM, low, high]`` over the seeds' finite values (NaN bounds with one), or None."""
    from agents import stats

    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return list(stats.interval(v, "iqm")) if len(v) else None


def leaderboard_rows(results: dict[str, dict], cells: list[Cell]) -> list[dict]:
    """One row per task x algo (task order of TASKS): seeds done of those asked, IQM and
    intervals of success and delta-v over seeds, the per-seed values."""
    pairs = {(c.task, c.algo) for c in cells} | {Cell.parse(k)[:2] for k in results}
    order = {t: i for i, t in enumerate(TASKS)}
    rows = []
    for task, algo in sorted(pairs, key=lambda p: (order.get(p[0], 99), p[1])):
        done = sorted((Cell.parse(k).seed, r) for k, r in results.items()
                      if Cell.parse(k)[:2] == (task, algo))
        asked = {c.seed for c in cells if (c.task, c.algo) == (task, algo)}
        rows.append({
            "task": task, "algo": algo, "env": TASKS[task].env if task in TASKS else "",
            "seeds": len(done), "missing": len(asked - {s for s, _ in done}),
            "success": _estimate([r.get("success_rate") for _, r in done]),
            "delta_v": _estimate([r.get("delta_v") for _, r in done]),
            "per_seed": {s: (r.get("success_rate"), r.get("delta_v")) for s, r in done},
        })
    return rows


def all_task_scores(rows, results) -> dict[str, tuple[np.ndarray, list[str]]]:
    """Per algorithm with >= 2 tasks: the success rates (seeds done on all its tasks x tasks)."""
    out = {}
    for algo in dict.fromkeys(r["algo"] for r in rows):
        tasks = [r["task"] for r in rows if r["algo"] == algo and r["seeds"]]
        seeds = set.intersection(*[{s for s in r["per_seed"]} for r in rows
                                   if r["algo"] == algo and r["seeds"]] or [set()])
        if len(tasks) >= 2 and seeds:
            out[algo] = (np.array([[results[f"{t}/{algo}/{s}"]["success_rate"] for t in tasks]
                                   for s in sorted(seeds)], dtype=float), tasks)
    return out


def _ci(e, spec):
    from agents import stats

    return "n/a" if e is None else stats.Estimate(*e).format(spec)


def markdown(rows, overall, header) -> str:
    from agents import stats

    lines = [*header, "", "IQM over seeds [95 % stratified-bootstrap interval] (agents.stats); "
             "with few seeds an interval is wide, and says so.", "",
             "| task | algo | seeds | success IQM | delta-v IQM [m/s] | success per seed | "
             "delta-v per seed [m/s] |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        seeds = f"{r['seeds']}" + (f" ({r['missing']} to run)" if r["missing"] else "")
        succ = ", ".join(f"{s}: {v[0]:.0%}" for s, v in r["per_seed"].items()
                         if v[0] is not None)
        dv = ", ".join(f"{s}: {v[1]:.3g}" for s, v in r["per_seed"].items() if v[1] is not None)
        lines.append(f"| {r['task']} | {r['algo']} | {seeds} | {_ci(r['success'], '.2f')} | "
                     f"{_ci(r['delta_v'], '.3g')} | {succ} | {dv} |")
    if overall:
        lines += ["", "Over all of an algorithm's tasks (seeds done on every one; the "
                  "bootstrap resamples the seeds of each task):", "",
                  "| algo | tasks | seeds | success IQM |", "|---|---|---|---|"]
        for algo, (scores, tasks) in overall.items():
            lines.append(f"| {algo} | {', '.join(tasks)} | {scores.shape[0]} | "
                         f"{stats.interval(scores, 'iqm').format('.2f')} |")
    return "\n".join(lines) + "\n"


CSV_FIELDS = ("task", "env", "algo", "seeds", "missing", "success_iqm", "success_low",
              "success_high", "delta_v_iqm", "delta_v_low", "delta_v_high", "success_per_seed",
              "delta_v_per_seed")


def csv_row(r: dict) -> dict:
    out = {k: r[k] for k in ("task", "env", "algo", "seeds", "missing")}
    for name in ("success", "delta_v"):
        e = r[name] or [None] * 3
        out.update({f"{name}_iqm": e[0], f"{name}_low": e[1], f"{name}_high": e[2]})
    out["success_per_seed"] = " ".join(f"{s}:{v[0]}" for s, v in r["per_seed"].items())
    out["delta_v_per_seed"] = " ".join(f"{s}:{v[1]}" for s, v in r["per_seed"].items())
    return out


def plot_bars(rows, path: Path):
    """The IQM success per task, one bar per algorithm, with its interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["success"] is not None]
    if not rows:
        return None
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    algos = list(dict.fromkeys(r["algo"] for r in rows))
    width = 0.8 / len(algos)
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(tasks) + 2), 3.6))
    for j, algo in enumerate(algos):
        for r in (r for r in rows if r["algo"] == algo):
            x = tasks.index(r["task"]) + (j - (len(algos) - 1) / 2) * width
            v, lo, hi = r["success"]
            err = [[v - lo], [hi - v]] if np.isfinite(lo) else None
            ax.bar(x, v, width, yerr=err, capsize=3, color=f"C{j}",
                   label=algo if r["task"] == next(t["task"] for t in rows
                                                   if t["algo"] == algo) else None)
    ax.set_xticks(range(len(tasks)), tasks)
    ax.set_ylabel("test success rate, IQM over seeds")
    ax.set_ylim(0, 1.05)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_leaderboard(s: Settings, cells: list[Cell], ledger: Ledger | None = None) -> Path:
    """``leaderboard[-<test set>].{md,csv,png}`` and ``profiles[-<test set>].png``."""
    from agents import stats

    results = collect(s.root, s.label, ledger)
    rows = leaderboard_rows(results, cells)
    overall = all_task_scores(rows, results)
    suffix = "" if s.label == "public" else f"-{s.label}"
    where = (f"env seeds [{s.test_seed}, {s.test_seed + s.episodes})" if s.label == "public"
             else f"the private test set {s.label} (its seeds are written nowhere)")
    header = [f"# Benchmark suite leaderboard ({s.label} test set)", "",
              f"{sum(r['seeds'] for r in rows)} cells finished, "
              f"{sum(r['missing'] for r in rows)} to run; {s.episodes} test episodes per cell, "
              f"{where}; budget: {s.steps or 'the recipes'} steps"
              + (f"; train args {' '.join(s.train_args)}" if s.train_args else "")
              + f"; written {datetime.date.today()}"]
    md = Path(s.root) / f"leaderboard{suffix}.md"
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(markdown(rows, overall, header))
    with open(md.with_suffix(".csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        w.writerows(csv_row(r) for r in rows)
    plot_bars(rows, md.with_suffix(".png"))
    taus = np.linspace(0.0, 1.0, 101)
    profiles = {a: stats.performance_profile(sc, taus) for a, (sc, _) in overall.items()}
    if profiles:
        stats.plot_profiles(profiles, taus, Path(s.root) / f"profiles{suffix}.png",
                            xlabel=r"test success rate $\tau$",
                            title="performance profiles over seeds and tasks")
    print(f"leaderboard: {md}, {md.with_suffix('.csv')}, {md.with_suffix('.png')}", flush=True)
    return md


def _plain(v):
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None
    return v


# --- the command line -----------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description="The benchmark suite: every task x algorithm x seed trained and evaluated "
                    "on held-out test episodes, resumable, one leaderboard (see the module "
                    "docstring of benchmarks/suite.py).", formatter_class=HelpFormatter)
    p.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    p.add_argument("--algos", nargs="+", default=None, choices=ALGO_NAMES,
                   help="default: each task's algorithms with a recipe")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds")
    p.add_argument("--steps", type=int, default=None,
                   help="train.py -n for every cell (default: the recipes' budgets)")
    p.add_argument("--episodes", type=int, default=100, help="test episodes per cell")
    p.add_argument("--test-seed", type=int, default=TEST_SEED,
                   help="seed of the first test episode; another one is a private test set")
    p.add_argument("--jobs", type=int, default=1, help="cells run at a time")
    p.add_argument("--root", type=Path, default=Path("logs/suite"), help="the suite folder")
    p.add_argument("--storage", default=None, metavar="URL",
                   help="Optuna RDB URL of the shared job ledger (sqlite:///suite.db, "
                        "postgresql+psycopg://user@host/db)")
    p.add_argument("--study-name", default="suite", help="the ledger's study")
    p.add_argument("--floor", action="store_true",
                   help="evaluate delta-v / fuel floor too (the opt extra; slow)")
    p.add_argument("--report", action="store_true", help="only rebuild the leaderboard")
    p.add_argument("--train-args", nargs=argparse.REMAINDER, default=[],
                   help="passed on to train.py (last on the command line)")
    return p


def check_settings(s: Settings, report: bool) -> None:
    """Record the settings in ``<root>/suite.yml``, or refuse other settings than recorded."""
    path = Path(s.root) / "suite.yml"
    if path.is_file():
        theirs = yaml.safe_load(path.read_text()) or {}
        if theirs != s.recorded() and not report:
            raise SystemExit(f"error: {path} records the settings {theirs}; this run has "
                             f"{s.recorded()} (use another --root, or the same settings)")
    elif not report:
        Path(s.root).mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(s.recorded(), sort_keys=False))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    for flag, value in (("--jobs", args.jobs), ("--steps", args.steps or 1)):
        if value < 1:
            raise SystemExit(f"error: {flag} must be an integer >= 1, got {value}")
    s = Settings(args.root, args.steps, args.episodes, tuple(args.train_args), args.test_seed,
                 args.floor)
    try:
        ranges = check_seeds(args.seeds, args.test_seed, args.episodes)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None
    if s.label != "public":
        ranges[-1] = f"test episodes: the private test set {s.label} ({args.episodes} episodes)"
    check_settings(s, args.report)
    cells, skipped = make_cells(args.tasks, args.algos, args.seeds)
    print("\n".join([f"suite {args.root}: {len(cells)} cells", *ranges]
                    + ([f"no recipe, skipped: {', '.join(skipped)}"] if skipped else [])),
          flush=True)
    ledger = Ledger(args.storage, args.study_name, s) if args.storage else None
    failed = []
    try:
        if not args.report:
            failed = (run_ledger(cells, s, ledger, args.jobs) if ledger is not None
                      else run_pool(cells, s, args.jobs))
    except KeyboardInterrupt:
        print("interrupted: the same command resumes the suite", file=sys.stderr, flush=True)
        return 130
    write_leaderboard(s, cells, ledger)
    if failed:
        print(f"{len(failed)} cell(s) failed: {', '.join(failed)}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
