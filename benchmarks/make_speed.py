"""Start-up costs a user sees: ``gym.make`` of the env against Pendulum's, in one process.

    python benchmarks/make_speed.py [--repeats 200]

Both envs are made once first (imports, registration, the first scenario parse), then made
``--repeats`` times interleaved; the medians and their ratio are printed. Also prints the wall
time of ``python train.py --help`` and ``python -m agents.evaluate --help`` (fresh processes).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

from machine import describe

ROOT = Path(__file__).resolve().parents[1]


def make_times(repeats: int) -> tuple[float, float]:
    """Median ``gym.make`` wall times [s] of Formation6DOF-v0 and Pendulum-v1 (interleaved)."""
    import gymnasium as gym

    import formation_env  # noqa: F401 -- registers the env

    gym.make("Formation6DOF-v0").close()
    gym.make("Pendulum-v1").close()
    ours, pendulum = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        gym.make("Formation6DOF-v0")
        t1 = time.perf_counter()
        gym.make("Pendulum-v1")
        t2 = time.perf_counter()
        ours.append(t1 - t0)
        pendulum.append(t2 - t1)
    return statistics.median(ours), statistics.median(pendulum)


def command_time(cmd: list[str], repeats: int = 3) -> float:
    """Best wall time [s] of a fresh process running ``cmd`` (output discarded)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       check=True)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=200, help="makes of each env (default 200)")
    args = p.parse_args(argv)
    if args.repeats < 1:
        raise SystemExit("error: --repeats must be >= 1")
    print(describe())
    ours, pendulum = make_times(args.repeats)
    print(f"gym.make  Formation6DOF-v0 {ours * 1e3:7.3f} ms   Pendulum-v1 {pendulum * 1e3:7.3f} ms"
          f"   ratio {ours / pendulum:5.2f} (median of {args.repeats}, interleaved)")
    for cmd in (["train.py", "--help"], ["-m", "agents.evaluate", "--help"]):
        wall = command_time([sys.executable, *cmd])
        print(f"python {' '.join(cmd):28s} {wall:6.2f} s (best of 3)")


if __name__ == "__main__":
    main()
