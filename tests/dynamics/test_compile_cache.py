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
