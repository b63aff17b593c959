"""A run folder (``<log-folder>/<algo>/<env>_<N>``): its layout, reading ``args.yml`` /
``config.yml``, the newest intact model, the integrity checks against ``manifest.json``
(:func:`agents.callbacks.check_run_files`) and the lock; shared by training
(:mod:`agents.session`), evaluation (:mod:`agents.evaluate`) and sweeps (:mod:`agents.tune`).

:class:`RunFolder` gathers these for one folder; the functions are the same steps for a path.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import yaml


class RunError(ValueError):
    """A refused run whose message already says what and where (printed as it is)."""


# --- run folders ------------------------------------------------------------------------------
def env_name(env_id: str) -> str:
    return env_id.split(":")[-1]


def next_run_dir(log_folder: str | Path, algo: str, env_id: str) -> Path:
    """``<log_folder>/<algo>/<env>_<N>`` with N one more than the largest present."""
    root = Path(log_folder) / algo
    name = env_name(env_id)
    ids = [0]
    if root.is_dir():
        for d in root.glob(f"{name}_*"):
            tail = d.name[len(name) + 1 :]
            if tail.isdigit():
                ids.append(int(tail))
    return root / f"{name}_{max(ids) + 1}"


def create_run_dir(log_folder, algo: str, env_id: str) -> tuple[Path, list[Path]]:
    """Create the next run folder (a fresh one even when another run takes a number at once);
    return it and the folders created for it, deepest first (see :func:`remove_run_dir`)."""
    while True:
        run_dir = next_run_dir(log_folder, algo, env_id)
        created = [d for d in (run_dir, *run_dir.parents) if not d.exists()]
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        try:
            run_dir.mkdir()
        except FileExistsError:
            continue
        return run_dir, created


def remove_run_dir(created: list[Path]) -> None:
    """Remove a run folder that failed during setup (nothing of value in it) and the parents
    created for it, if they are empty."""
    if created:
        shutil.rmtree(created[0], ignore_errors=True)
    for parent in created[1:]:
        try:
            parent.rmdir()
        except OSError:
            break


def model_zip_problem(path: Path) -> tuple[int | None, str | None]:
    """``(num_timesteps, None)`` when ``path`` is a complete SB3 model zip (every member's CRC
    checks out and ``data`` names the step count), else ``(None, why)``."""
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                return None, f"member {bad} is corrupt"
            names = set(zf.namelist())
            for member in ("data", "policy.pth"):
                if member not in names:
                    return None, f"not a complete SB3 model zip: no {member!r} member"
            steps = int(json.loads(zf.read("data"))["num_timesteps"])
    except (zipfile.BadZipFile, zipfile.LargeZipFile) as err:
        return None, f"not a complete zip file: {err}"
    except (OSError, EOFError, ValueError, KeyError, TypeError) as err:
        return None, f"unreadable: {type(err).__name__}: {err}"
    return steps, None


def vecnormalize_problem(path: Path | None) -> str | None:
    """Why the VecNormalize file ``path`` cannot be used (None: it loads)."""
    from stable_baselines3.common.vec_env import VecNormalize

    if path is None or not path.is_file():
        return "missing"
    try:
        with open(path, "rb") as f:
            obj = pickle.load(f)
    except Exception as err:  # a truncated or foreign pickle: anything may come out
        return f"damaged ({type(err).__name__}: {err})"
    if not isinstance(obj, VecNormalize):
        return f"not VecNormalize statistics (a {type(obj).__name__})"
    return None


def latest_model(run_dir: Path, env_id: str, report=print) -> tuple[Path, Path]:
    """The newest *loadable* model of a run -- the final model or a checkpoint, by step count
    (the final model first at equal steps) -- and the path of its VecNormalize file (which may
    not exist). Damaged zips are skipped; ``report`` gets a line for each one."""
    candidates = []  # (path, vecnormalize path, is final, step count from the name or None)
    final = run_dir / f"{env_name(env_id)}.zip"
    if final.is_file():
        candidates.append((final, run_dir / "vecnormalize.pkl", True, None))
    for ckpt in run_dir.glob("rl_model_*_steps.zip"):
        steps = ckpt.stem.split("_")[-2]
        if steps.isdigit():
            vn = run_dir / f"rl_model_vecnormalize_{steps}_steps.pkl"
            candidates.append((ckpt, vn, False, int(steps)))
    if not candidates:
        raise RunError(f"--resume {run_dir}: no model (no final model, no checkpoint)")
    from agents.run_files import file_problem, read_manifest

    manifest = read_manifest(run_dir)
    good, bad = [], []
    for path, vn, is_final, named in candidates:
        why = file_problem(run_dir, path.name, manifest)  # before anything is unpickled
        steps, why = (None, why) if why else model_zip_problem(path)
        (bad if why else good).append((path, vn, is_final, steps if steps is not None else named,
                                       why))
    if not good:
        raise RunError(f"--resume {run_dir}: no loadable model: "
                         + "; ".join(f"{p.name} ({why})" for p, _, _, _, why in bad))
    path, vn, _, steps, _ = max(good, key=lambda c: (c[3], c[2], c[0].stat().st_mtime))
    for bad_path, _, is_final, named, why in bad:
        if is_final or named > steps:
            kind = "checkpoint" if path != final else "model"
            report(f"resume: {bad_path.name} is damaged ({why}); falling back to {path.name}, "
                   f"the newest intact {kind}")
        else:
            report(f"resume: ignoring the damaged older {bad_path.name} ({why})")
    return path, vn


#: The lock file of a run folder (:func:`lock_run_dir`).
LOCK_NAME = ".train.lock"


def lock_run_dir(run_dir: Path) -> int:
    """Take the run folder's exclusive lock (``fcntl.flock`` on ``.train.lock``, which then
    holds this pid) and return its file descriptor: closing it, or the end of the process
    however it ends, releases the lock. :class:`RunError` naming the holder's pid when
    another process has it."""
    import fcntl

    fd = os.open(run_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise RunError(f"{run_dir} is in use by process {holder} (it holds "
                       f"{run_dir / LOCK_NAME}); wait for it to end, or stop it") from None
    except BaseException:
        os.close(fd)
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def unlock_run_dir(fd: int | None) -> None:
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass


def remove_stale_temp_files(run_dir: Path) -> None:
    """Leftovers of a process killed while writing (``.<name>.<pid>.tmp`` of a dead pid)."""
    from agents.run_files import temp_file_pid

    for path in run_dir.iterdir():
        pid = temp_file_pid(path)
        if pid is None:
            continue
        try:
            os.kill(pid, 0)
            continue  # that process still runs
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        path.unlink(missing_ok=True)


def plain(value):
    """YAML-safe copy (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def read_mapping(path: Path) -> dict:
    """A run's YAML file as a mapping, or ``ValueError`` naming the file and what is wrong."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot be read ({type(err).__name__}: {err})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ValueError(f"{path}: not valid YAML ({getattr(err, 'problem', None) or err}"
                         f"{where})") from None
    if data is None:
        raise ValueError(f"{path}: the file is empty")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: must be a mapping of fields, got a {type(data).__name__}")
    return data


def buffer_path(run_dir: Path, model_path: Path) -> Path:
    """The replay buffer saved with ``model_path``: ``replay_buffer.pkl`` beside the final
    model, ``rl_model_replay_buffer_<steps>_steps.pkl`` beside a checkpoint."""
    if model_path.name.startswith("rl_model_") and model_path.stem.endswith("_steps"):
        steps = model_path.stem.split("_")[-2]
        return run_dir / f"rl_model_replay_buffer_{steps}_steps.pkl"
    return run_dir / "replay_buffer.pkl"


# --- loading a run ----------------------------------------------------------------------------
def read_run(run_dir: Path | str) -> tuple[dict, dict]:
    """(args, hyperparams) saved by train.py in ``run_dir``; ``ValueError`` (one line naming the
    file) for an empty, invalid or non-mapping file."""
    from agents.run_files import check_run_files

    run_dir = Path(run_dir)
    check_run_files(run_dir, ["args.yml", "config.yml"])  # size and SHA-256 (manifest.json)
    args = read_mapping(run_dir / "args.yml")
    for key in ("algo", "env"):
        if key not in args:
            raise ValueError(f"{run_dir / 'args.yml'}: field {key!r} is missing")
    hp = {}
    if (run_dir / "config.yml").is_file():
        hp = read_mapping(run_dir / "config.yml")
    return args, hp


def _intact(path: Path) -> bool:
    return path.is_file() and model_zip_problem(path)[1] is None


def model_file(run_dir: Path, which: str = "best", report=print) -> tuple[Path, Path | None]:
    """(model zip, matching VecNormalize file or None) for ``which``: best, final or a step.

    A damaged (truncated) zip is skipped for ``best`` and ``final`` with a line to ``report``:
    best falls back to the final model, the final model to the newest intact checkpoint."""
    run_dir = Path(run_dir)
    args, _ = read_run(run_dir)
    final = run_dir / f"{args['env'].split(':')[-1]}.zip"
    best = run_dir / "best_model.zip"
    if which == "best" and best.is_file():
        if _intact(best):
            return best, _existing(run_dir / "best_model_vecnormalize.pkl")
        report(f"{best.name} is damaged ({model_zip_problem(best)[1]}); using the final model")
    if which in ("best", "final", "last"):
        if _intact(final):
            return final, _existing(run_dir / "vecnormalize.pkl")
        checkpoints = [c for c in sorted(run_dir.glob("rl_model_*_steps.zip"), key=_steps)
                       if _intact(c)]
        if final.is_file():
            instead = (f"using {checkpoints[-1].name}, the newest intact checkpoint"
                       if checkpoints else "and no checkpoint is intact")
            report(f"{final.name} is damaged ({model_zip_problem(final)[1]}); {instead}")
        if checkpoints:
            return checkpoints[-1], _existing(_checkpoint_vecnorm(checkpoints[-1]))
        raise FileNotFoundError(f"no intact model in {run_dir}")
    try:
        step = int(which)
    except ValueError:
        raise ValueError(f"--load must be best, final or a checkpoint step, "
                         f"got {which!r}") from None
    path = run_dir / f"rl_model_{step}_steps.zip"
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint {path}")
    why = model_zip_problem(path)[1]
    if why is not None:
        raise ValueError(f"{path} is damaged ({why})")
    return path, _existing(_checkpoint_vecnorm(path))


def _steps(path: Path) -> int:
    tail = path.stem.split("_")[-2]
    return int(tail) if tail.isdigit() else -1


def _checkpoint_vecnorm(path: Path) -> Path:
    return path.with_name(f"rl_model_vecnormalize_{_steps(path)}_steps.pkl")


def _existing(path: Path) -> Path | None:
    return path if path.is_file() else None


def load_policy(run_dir: Path | str, venv_factory, which: str = "best", device: str = "cpu"):
    """(model, venv) for a run: the venv from ``venv_factory(normalize_path)``."""
    from agents import ALGOS

    run_dir = Path(run_dir)
    args, hp = read_run(run_dir)
    if args["algo"] not in ALGOS:
        raise ValueError(f"{run_dir / 'args.yml'}: field algo is {args['algo']!r}, not one of "
                         f"{', '.join(sorted(ALGOS))}")
    path, vecnorm = model_file(run_dir, which)
    from agents.run_files import check_run_files

    # before anything is unpickled: a damaged or swapped file is refused in one line
    check_run_files(run_dir, [path.name, *([vecnorm.name] if vecnorm is not None else [])])
    if hp.get("normalize") and vecnorm is None:
        raise FileNotFoundError(
            f"{path.name} was trained with VecNormalize but its statistics "
            f"file is missing in {run_dir}"
        )
    venv = venv_factory(vecnorm if hp.get("normalize") else None)
    # SB3 builds a HerReplayBuffer on load and needs the env for it (a small one: evaluation
    # does not train)
    her = {"env": venv, "custom_objects": {"buffer_size": 1}} \
        if "HerReplayBuffer" in str(hp.get("replay_buffer_class", "")) else {}
    from agents.envs import quiet_load

    with quiet_load():
        model = ALGOS[args["algo"]].load(str(path), device=device, **her)
    return model, venv, path


def tensorboard_dir(args, run_dir: Path) -> str | None:
    """Where TensorBoard logs go: ``-tb DIR``, else the run folder's ``tb/``; None for
    ``-tb ""``."""
    tb = getattr(args, "tensorboard_log", None)
    if tb is None:
        return str(run_dir / "tb")
    return str(tb) or None


class RunFolder:
    """One run folder: ``RunFolder(path)``, or :meth:`next` / :meth:`create` for a new run.

    The methods are the module's functions for this folder (no other state than the path and,
    while :meth:`lock` holds it, the lock's file descriptor)."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.lock_fd: int | None = None

    def __repr__(self):
        return f"RunFolder({str(self.path)!r})"

    @classmethod
    def next(cls, log_folder: str | Path, algo: str, env_id: str) -> RunFolder:
        """The folder a new run would get (:func:`next_run_dir`; nothing is created)."""
        return cls(next_run_dir(log_folder, algo, env_id))

    @classmethod
    def create(cls, log_folder, algo: str, env_id: str) -> tuple[RunFolder, list[Path]]:
        """A new run folder and the folders created for it (:func:`create_run_dir`)."""
        path, created = create_run_dir(log_folder, algo, env_id)
        return cls(path), created

    def read(self) -> tuple[dict, dict]:
        """(args, hyperparams) of ``args.yml`` / ``config.yml`` (:func:`read_run`)."""
        return read_run(self.path)

    def model_file(self, which: str = "best", report=print) -> tuple[Path, Path | None]:
        """The model to evaluate and its VecNormalize file (:func:`model_file`)."""
        return model_file(self.path, which, report)

    def latest_model(self, env_id: str, report=print) -> tuple[Path, Path]:
        """The newest intact model to resume from (:func:`latest_model`)."""
        return latest_model(self.path, env_id, report)

    def buffer_path(self, model_path: Path) -> Path:
        return buffer_path(self.path, model_path)

    def lock(self) -> int:
        """Take the folder's lock (:func:`lock_run_dir`); :meth:`unlock` releases it."""
        self.lock_fd = lock_run_dir(self.path)
        return self.lock_fd

    def unlock(self) -> None:
        unlock_run_dir(self.lock_fd)
        self.lock_fd = None

    def remove_stale_temp_files(self) -> None:
        remove_stale_temp_files(self.path)
