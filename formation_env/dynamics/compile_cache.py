"""The compiled kernels' first run: a notice while numba compiles, and a damaged cache rebuilt.

The kernels are compiled by numba on first use and cached on disk (``cache=True``: next to the
sources in ``__pycache__``, or under ``NUMBA_CACHE_DIR`` when that is set), so the compile is
paid once per machine and install, not per run. On the project's 2-core machine that first
compile takes about 2 minutes for a training run, silently; later processes load the cache in
a few seconds. Two things here make that first run behave:

* :func:`install` registers a listener on numba's ``"numba:compile"`` event, which numba fires
  only on a cache *miss*: the first miss of a ``formation_env`` function in a process prints a
  one-line notice to stderr (what, why, about how long, where the cache goes), and each
  top-level compile of more than :data:`REPORT_AFTER_S` prints its time. A cache hit prints
  nothing. ``FORMATION_ENV_COMPILE_NOTICE=0`` silences both.
* A damaged cache file (an empty or truncated index, a corrupt data file: an interrupted write
  on a full disk, a copied tree) made numba raise ``EOFError`` / ``UnpicklingError`` at the
  first step until ``__pycache__`` was deleted by hand. Numba's loaders are wrapped so that
  such a file of this package's is removed, reported once, and treated as a miss: the kernel
  is recompiled and the cache rewritten. Files of other packages are left to numba as they are.

* A stale entry: numba keys a function's cache entry on its own source file only, so a change
  to a function it inlines from another module (the task's features into the compiled step,
  ``vec3`` into the kernel, the state layout everywhere) left the old machine code in use,
  silently, until the caller's file was touched. Every cache entry of this package is keyed
  on the package's numba sources too (:func:`sources_digest`: the SHA-256 of every module of
  the package that uses numba): any change to one of them recompiles them all, once.

None of this touches the hot path: it acts only when numba looks up or builds a compiled
version.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
import threading
import time
from pathlib import Path

from numba.core import event

#: A top-level compile that takes longer than this [s] reports its time.
REPORT_AFTER_S = 2.0
#: The package whose compiled functions these hooks look after.
_OURS = "formation_env"
#: What a damaged pickle raises while numba reads it.
_DAMAGED = (EOFError, pickle.UnpicklingError, ValueError, TypeError, AttributeError, IndexError,
            KeyError, ImportError, MemoryError)

_lock = threading.Lock()
_installed = False


def _say(text: str) -> None:
    """One line on stderr; a closed or broken stream is ignored (the compile goes on)."""
    if os.environ.get("FORMATION_ENV_COMPILE_NOTICE", "1") == "0":
        return
    try:
        sys.stderr.write(f"formation_env: {text}\n")
        sys.stderr.flush()
    except (OSError, ValueError, AttributeError):
        pass


def _is_ours(dispatcher) -> bool:
    """Whether a dispatcher (or a numba Cache: its ``_py_func``) is of this package."""
    func = getattr(dispatcher, "py_func", None) or getattr(dispatcher, "_py_func", None)
    module = getattr(func, "__module__", "") or ""
    return module.split(".")[0] == _OURS


def _cache_dir(dispatcher) -> str:
    path = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    return str(path) if path else "numba's cache folder"


class _CompileNotice(event.Listener):
    """The ``numba:compile`` listener (events nest: a kernel compiles its callees inside)."""

    def __init__(self):
        self.depth = 0
        self.t0 = 0.0
        self.announced = False

    def on_start(self, event) -> None:
        dispatcher = (event.data or {}).get("dispatcher")
        if not _is_ours(dispatcher):
            return
        with _lock:
            self.depth += 1
            if self.depth > 1:
                return
            self.t0 = time.perf_counter()
            if not self.announced:
                self.announced = True
                _say("compiling the physics kernels for this machine (numba, once: about 1-3 "
                     f"minutes on 2 cores); later runs load them from {_cache_dir(dispatcher)}")

    def on_end(self, event) -> None:
        dispatcher = (event.data or {}).get("dispatcher")
        if not _is_ours(dispatcher):
            return
        with _lock:
            self.depth = max(0, self.depth - 1)
            if self.depth:
                return
            took = time.perf_counter() - self.t0
        if took > REPORT_AFTER_S:
            name = getattr(getattr(dispatcher, "py_func", None), "__qualname__", "kernel")
            _say(f"compiled {name} in {took:.0f} s (cached)")


#: The package folder whose numba sources key the cache entries.
_PACKAGE_DIR = Path(__file__).resolve().parents[1]


def sources_digest(root: Path = _PACKAGE_DIR) -> bytes:
    """SHA-256 of the relative paths and contents of every ``.py`` file under ``root`` that
    mentions numba (the modules whose functions are compiled or inlined into compiled ones),
    in path order. Reading and hashing them takes a few milliseconds, once per process."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        data = path.read_bytes()
        if b"numba" in data:
            h.update(path.relative_to(root).as_posix().encode())
            h.update(len(data).to_bytes(8, "little"))
            h.update(data)
    return h.digest()


_digest: bytes | None = None


def _keyed(cache) -> None:
    """Key ``cache``'s index on :func:`sources_digest` as well as numba's own stamp (the
    function's file), once per cache object of this package's functions."""
    global _digest
    if getattr(cache, "_formation_env_keyed", False) or not _is_ours(cache):
        return
    if _digest is None:
        _digest = sources_digest()
    cache_file = cache._cache_file
    cache_file._source_stamp = (cache_file._source_stamp, _digest)
    cache._formation_env_keyed = True


def _key_entries(cls) -> None:
    """Wrap ``Cache.load_overload`` and ``Cache.save_overload`` so that every index of this
    package's functions is read and written under :func:`_keyed`'s stamp."""
    load_overload, save_overload = cls.load_overload, cls.save_overload

    def load(self, sig, target_context):
        _keyed(self)
        return load_overload(self, sig, target_context)

    def save(self, sig, data):
        _keyed(self)
        return save_overload(self, sig, data)

    cls.load_overload, cls.save_overload = load, save


def _guard_loader(cls) -> None:
    """Wrap ``Cache.load_overload`` (see the module docstring): removing the index of a damaged
    entry is enough, as numba then recompiles and rewrites the index and data file 1."""
    load_overload = cls.load_overload

    def guarded(self, sig, target_context):
        try:
            return load_overload(self, sig, target_context)
        except _DAMAGED as err:
            module = getattr(getattr(self, "_py_func", None), "__module__", "") or ""
            if module.split(".")[0] != _OURS:
                raise
            index = self._cache_file._index_path
            _say(f"damaged compile cache of {self._py_func.__qualname__} "
                 f"({type(err).__name__}: {err}); "
                 f"removed {index}, recompiling")
            try:
                os.unlink(index)
            except OSError:
                pass
            return None  # a cache miss

    cls.load_overload = guarded


def install() -> None:
    """Register the compile notice and guard the cache loaders (once per process; numba
    versions without these internals are left as they are)."""
    global _installed
    if _installed:
        return
    _installed = True
    event.register("numba:compile", _CompileNotice())
    try:
        from numba.core.caching import Cache
    except ImportError:  # pragma: no cover - a numba with another cache layout
        return
    if hasattr(Cache, "load_overload"):
        _guard_loader(Cache)
    if hasattr(Cache, "save_overload") and hasattr(Cache, "load_overload"):
        _key_entries(Cache)
