"""The crash-safe files of a run folder (:func:`write_files`): each written to a hidden temporary
name beside it (``.<name>.<pid>.tmp``), synced and only then ``os.replace``-d over the old one,
signals deferred meanwhile (:data:`agents.interrupts.INTERRUPTS`); and ``manifest.json``, the
size and SHA-256 of every file written in a tracked folder, checked before a file is unpickled
(:func:`check_run_files`). See :mod:`agents.callbacks` for what the manifest does and does not
guard against."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import threading
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from agents.interrupts import INTERRUPTS, Interrupts

# --- crash-safe files -------------------------------------------------------------------------
Writer = Callable[[BinaryIO], None]


def temp_path(path: Path | str) -> Path:
    """The hidden temporary name ``path`` is written under before it is moved into place."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


_TEMP_NAME = re.compile(r"^\..+\.(\d+)\.(tmp|sb3\.npz)$")


def temp_file_pid(path: Path | str) -> int | None:
    """The writer's pid if ``path`` is a temporary file of :func:`temp_path` (or SB3's scratch
    ``evaluations`` file), else None."""
    match = _TEMP_NAME.match(Path(path).name)
    return int(match.group(1)) if match else None


def is_temp_file(path: Path | str) -> bool:
    """A leftover of :func:`temp_path` (a process killed with SIGKILL while writing)."""
    return temp_file_pid(path) is not None


def _open_temp(path: Path) -> BinaryIO:
    """The one place temporary files are opened (the interrupt tests wrap it)."""
    return open(path, "wb")


def write_files(files: list[tuple[Path | str, Writer]],
                interrupts: Interrupts = INTERRUPTS) -> None:
    """Write each ``(path, writer)``: ``writer(f)`` fills a temporary file beside ``path``;
    when all are written and synced they are ``os.replace``-d into place in the given order
    (put the file that marks the set complete, e.g. the model zip, last). Signals are
    deferred meanwhile; on any error the temporary files are removed and the old files stay.

    In a folder registered with :func:`track_manifest`, ``manifest.json`` is updated first
    (the new size and SHA-256 of each file, the previous ones kept beside them), so a crash
    between the two leaves files that the manifest still accepts."""
    temps: list[Path] = []
    with interrupts.deferred():
        try:
            for path, writer in files:
                tmp = temp_path(path)
                temps.append(tmp)
                with _open_temp(tmp) as f:
                    writer(f)
                    f.flush()
                    os.fsync(f.fileno())
            written = [(Path(path), tmp) for (path, _), tmp in zip(files, temps, strict=True)]
            _record(written, temps)
            for path, tmp in written:
                os.replace(tmp, path)
        except BaseException:
            for tmp in temps:
                try:
                    tmp.unlink()
                except OSError:
                    pass
            raise


# --- the run folder's manifest ----------------------------------------------------------------
MANIFEST = "manifest.json"
_TRACKED: dict[Path, bool] = {}
_MANIFEST_LOCK = threading.RLock()


class RunFileError(ValueError):
    """A run folder's file that differs from its ``manifest.json`` (a one-line message)."""


def sha256_file(path: Path | str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def track_manifest(run_dir: Path | str, new_run: bool) -> None:
    """From now on :func:`write_files` records the files it writes in ``run_dir`` in its
    ``manifest.json``. ``new_run``: the folder holds no earlier file, so the manifest lists
    them all (a file it does not name was not written by the trainer); a resumed run from
    before manifests existed starts one that covers the files written from now on."""
    run_dir = Path(run_dir).resolve()
    with _MANIFEST_LOCK:
        _TRACKED[run_dir] = new_run or bool((read_manifest(run_dir) or {}).get("all_files"))


def untrack_manifest(run_dir: Path | str) -> None:
    with _MANIFEST_LOCK:
        _TRACKED.pop(Path(run_dir).resolve(), None)


def read_manifest(run_dir: Path | str) -> dict | None:
    """``manifest.json`` of ``run_dir`` (None when there is none: a run from before manifests);
    :class:`RunFileError` when it is not one."""
    path = Path(run_dir) / MANIFEST
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        files = data["files"]
        if not isinstance(files, dict):
            raise TypeError("files is not a mapping")
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise RunFileError(f"{path}: damaged ({type(err).__name__}: {err}); the run's files "
                           "cannot be checked") from None
    return data


def _write_manifest(run_dir: Path, data: dict) -> Path:
    tmp = temp_path(run_dir / MANIFEST)
    with _open_temp(tmp) as f:
        f.write(json.dumps(data, indent=1, sort_keys=True).encode())
        f.flush()
        os.fsync(f.fileno())
    return tmp


def _record(written: list[tuple[Path, Path]], temps: list[Path]) -> None:
    """Put the new files' sizes and hashes into their tracked folders' manifests (moved into
    place before the files themselves)."""
    with _MANIFEST_LOCK:
        by_dir: dict[Path, list[tuple[Path, Path]]] = {}
        for path, tmp in written:
            folder = path.parent.resolve()
            if folder in _TRACKED and path.name != MANIFEST:
                by_dir.setdefault(folder, []).append((path, tmp))
        for folder, items in by_dir.items():
            data = read_manifest(folder) or {"version": 1, "files": {}}
            data["all_files"] = _TRACKED[folder]
            for path, tmp in items:
                old = data["files"].get(path.name)
                entry = {"size": tmp.stat().st_size, "sha256": sha256_file(tmp)}
                if old:
                    entry["previous"] = {"size": old["size"], "sha256": old["sha256"]}
                data["files"][path.name] = entry
            tmp = _write_manifest(folder, data)
            temps.append(tmp)
            os.replace(tmp, folder / MANIFEST)


def remove_files(paths: list[Path]) -> None:
    """Delete files of a run folder and their manifest entries (files first: a crash leaves an
    entry for a missing file, which no check asks about)."""
    with _MANIFEST_LOCK:
        for path in paths:
            Path(path).unlink(missing_ok=True)
        by_dir: dict[Path, list[str]] = {}
        for path in paths:
            folder = Path(path).parent.resolve()
            if folder in _TRACKED:
                by_dir.setdefault(folder, []).append(Path(path).name)
        for folder, names in by_dir.items():
            data = read_manifest(folder)
            if data is None or not any(n in data["files"] for n in names):
                continue
            for name in names:
                data["files"].pop(name, None)
            tmp = _write_manifest(folder, data)
            os.replace(tmp, folder / MANIFEST)


def file_problem(run_dir: Path | str, name: str, manifest: dict | None) -> str | None:
    """Why ``run_dir/name`` differs from what ``manifest`` (:func:`read_manifest`) records
    (None: it matches, or there is nothing to check it against). Never unpickles anything."""
    path = Path(run_dir) / name
    if manifest is None or not path.is_file():
        return None
    entry = manifest["files"].get(name)
    if entry is None:
        return ("not recorded in manifest.json (not written by the trainer)"
                if manifest.get("all_files") else None)
    size = path.stat().st_size
    accepted = [entry, entry.get("previous")]
    accepted = [e for e in accepted if isinstance(e, dict)]
    if all(size != e.get("size") for e in accepted):
        return f"{size} bytes, manifest.json records {entry.get('size')} (truncated or altered)"
    digest = sha256_file(path)
    if all(digest != e.get("sha256") for e in accepted):
        return "its SHA-256 differs from manifest.json's (altered or damaged)"
    return None


def check_run_files(run_dir: Path | str, names) -> None:
    """Check the files ``names`` of a run folder against its ``manifest.json`` -- size and
    SHA-256, without unpickling anything -- and raise :class:`RunFileError` (a one-line
    message naming the file) for the first that differs. Call it *before* loading a run's
    model zip, ``vecnormalize.pkl`` or replay buffer.

    Names that do not exist are left to the caller; a run without a manifest (written before
    manifests existed) cannot be checked and passes. The check catches truncated and damaged
    files, not a malicious folder: whoever wrote the files can write the manifest too, and
    loading a run folder from someone else runs their code, like any pickle."""
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    for name in names:
        problem = file_problem(run_dir, name, manifest)
        if problem is not None:
            raise RunFileError(f"{run_dir / name}: {problem}; refusing to load it")


def write_file(path: Path | str, writer: Writer) -> None:
    write_files([(path, writer)])


def model_writer(model) -> Writer:
    """An SB3 model zip (``model.save``)."""
    return lambda f: model.save(f)


def replay_buffer_writer(model) -> Writer:
    """The replay buffer pickle (what ``model.save_replay_buffer`` writes)."""
    from stable_baselines3.common.save_util import save_to_pkl

    return lambda f: save_to_pkl(f, model.replay_buffer)


def vecnormalize_writer(vecnorm) -> Writer:
    """The VecNormalize statistics (what ``VecNormalize.save`` writes)."""
    return lambda f: pickle.dump(vecnorm, f)


def yaml_writer(data) -> Writer:
    import yaml

    return lambda f: f.write(yaml.safe_dump(data, sort_keys=False).encode())


def npz_writer(**arrays) -> Writer:
    return lambda f: np.savez(f, **arrays)


def save_model(model, path: Path | str) -> None:
    """``model.save(path)``, crash-safe (the ``save_fn`` of :class:`SuccessEvalCallback`)."""
    write_file(path, model_writer(model))
