"""Run ``train.py`` with a deterministic Ctrl-C: ``python tests/agents/signal_at_step.py STEP
SIGNAL COUNT -- TRAIN_ARGS...`` sends SIGNAL (``SIGINT`` or ``SIGTERM``) COUNT times to the
training process itself, from the first env step at which ``num_timesteps >= STEP`` (inside a
callback, so at a reproducible point of the run instead of after a sleep); ``group:SIGINT``
sends it to the whole process group instead, as Ctrl-C in a terminal does (start the command
in a session of its own). The interrupt tests run it as a subprocess to see the real exit
status and output.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def install(step: int, signum: int, count: int, setattr=setattr, group=False) -> None:
    """Make :class:`agents.callbacks.EpisodeInfoCallback` (the first callback of every run)
    send the signals once ``num_timesteps >= step`` (in-process tests pass
    ``monkeypatch.setattr`` to undo it)."""
    from agents.callbacks import EpisodeInfoCallback

    original = EpisodeInfoCallback._on_step
    fired = []

    def on_step(self):
        if not fired and self.num_timesteps >= step:
            fired.append(self.num_timesteps)
            for _ in range(count):
                if group:
                    os.killpg(os.getpgrp(), signum)
                else:
                    os.kill(os.getpid(), signum)
            if group:
                _check_workers(self.training_env)
        return original(self)

    setattr(EpisodeInfoCallback, "_on_step", on_step)


def _check_workers(venv) -> None:
    """SubprocVecEnv workers that the group signal killed end the run with an error (a worker
    that lives is waited for up to a second: a dying one is seen at once)."""
    while venv is not None and not hasattr(venv, "processes"):
        venv = getattr(venv, "venv", None)
    for process in getattr(venv, "processes", ()):
        process.join(timeout=1.0)
        if not process.is_alive():
            raise RuntimeError(f"SubprocVecEnv worker {process.pid} died of the signal")


def main(argv: list[str]) -> None:
    step, name, count, sep, *train_argv = argv
    assert sep == "--", "usage: signal_at_step.py STEP SIGNAL COUNT -- TRAIN_ARGS..."
    group = name.startswith("group:")
    install(int(step), getattr(signal, name.removeprefix("group:")), int(count), group=group)
    from agents.train import main as train_main

    train_main(train_argv)


if __name__ == "__main__":
    main(sys.argv[1:])
