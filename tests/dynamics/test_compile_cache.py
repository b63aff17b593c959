"""The first compile is announced, a cache hit is silent, and a damaged cache file is rebuilt.

Each case runs a fresh interpreter with its own NUMBA_CACHE_DIR, on one small kernel function.
"""

import os
import subprocess
import sys
from pathlib import Path

CODE = "from formation_env.dynamics import kernel; print(repr(kernel._density(300e3)[0]))"


def _run(cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env.pop("FORMATION_ENV_COMPILE_NOTICE", None)
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True,
                         timeout=1800)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    return out


def _files(cache: Path, suffix: str) -> list[Path]:
    found = sorted(cache.rglob(f"kernel._density-*{suffix}"))
    assert found, f"no {suffix} cache file in {cache}"
    return found


def test_compile_notice_cache_hit_and_damaged_cache_files(tmp_path):
    cold = _run(tmp_path)
    assert "compiling the physics kernels" in cold.stderr
    value = cold.stdout
    warm = _run(tmp_path)
    assert warm.stderr == "" and warm.stdout == value

    for damage in (b"", b"garbage\n"):  # an empty index, then a corrupt data file
        suffix = ".nbi" if damage == b"" else ".nbc"
        for f in _files(tmp_path, suffix):
            f.write_bytes(damage)
        rebuilt = _run(tmp_path)
        assert "damaged compile cache of _density" in rebuilt.stderr
        assert rebuilt.stdout == value
        again = _run(tmp_path)  # the cache was rewritten: a plain hit
        assert again.stderr == "" and again.stdout == value


def test_notice_can_be_silenced(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "FORMATION_ENV_COMPILE_NOTICE": "0"}
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True,
                         timeout=1800)
    assert out.returncode == 0 and out.stderr == ""


def test_a_change_to_any_numba_source_recompiles(tmp_path):
    """The entries are keyed on the package's numba sources: the same cache under another
    digest (as after an edit of a module the function inlines) is a miss, not stale code."""
    cold = _run(tmp_path)
    assert "compiling the physics kernels" in cold.stderr
    assert _run(tmp_path).stderr == ""  # a hit under the same sources
    code = ("from formation_env.dynamics import compile_cache, kernel; "
            "compile_cache._digest = b'another source tree'; "
            "print(repr(kernel._density(300e3)[0]))")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    env.pop("FORMATION_ENV_COMPILE_NOTICE", None)
    edited = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=1800)
    assert edited.returncode == 0, edited.stderr
    assert "compiling the physics kernels" in edited.stderr
    assert edited.stdout == cold.stdout


def test_the_sources_digest_follows_the_numba_modules(tmp_path):
    from formation_env.dynamics import compile_cache

    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "a.py").write_text("from numba import njit\nX = 1\n")
    (tmp_path / "b.py").write_text("X = 1\n")  # no numba: not a source of compiled code
    d0 = compile_cache.sources_digest(tmp_path)
    (tmp_path / "b.py").write_text("X = 2\n")
    assert compile_cache.sources_digest(tmp_path) == d0
    (tmp_path / "sub" / "a.py").write_text("from numba import njit\nX = 2\n")
    assert compile_cache.sources_digest(tmp_path) != d0
    assert compile_cache.sources_digest() == compile_cache.sources_digest()
