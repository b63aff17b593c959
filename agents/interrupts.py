"""Signals and output of a run: Ctrl-C, SIGTERM and SIGHUP counted and deferred while files are
written (:class:`Interrupts`, the one :data:`INTERRUPTS`), and stdout / stderr that survive a
closed pipe or terminal (:func:`pipe_safe_output`); see :mod:`agents.train` for what each
signal does."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

# --- signals ----------------------------------------------------------------------------------
#: The signals that ask a run to stop and save: Ctrl-C, ``kill`` and a closed terminal / SSH
#: session (SIGHUP).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))


class Interrupts:
    """Ctrl-C (SIGINT), SIGTERM and SIGHUP as a *request* to stop, honoured at the next step
    boundary.

    The handler never raises into library code while it trains or saves; it only counts:

    1. the first signal sets :attr:`requested`; :class:`StoppableCallbackList` ends
       ``model.learn`` after the current env step and the trainer saves the run;
    2. a second one is only acknowledged (the stop is already under way);
    3. a third one, *outside* a file write, aborts at once (``KeyboardInterrupt``): no final
       save, the run folder keeps the complete files written before.

    While :meth:`deferred` is active (any :func:`write_files` call) every signal is only
    counted, so no number of Ctrl-C can leave a file half-written. Once the final save is done
    (:attr:`saved`) signals are only counted too, except during the final evaluation
    (:meth:`abortable`), which any signal ends.
    """

    def __init__(self) -> None:
        self.count = 0
        self.signame: str | None = None
        self._writing = 0
        self._abortable = False
        self.saved = False
        self._previous: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.count > 0

    def install(self) -> bool:
        """Take over SIGINT, SIGTERM and SIGHUP (main thread only; False elsewhere)."""
        self.count, self.signame, self._writing, self._abortable = 0, None, 0, False
        self.saved = False
        try:
            for signum in STOP_SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        except ValueError:  # not the main thread: signals stay as they are
            self.restore()
            return False
        return True

    def restore(self) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous = {}

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Signals are only counted inside (file writes)."""
        self._writing += 1
        try:
            yield
        finally:
            self._writing -= 1

    @contextmanager
    def abortable(self) -> Iterator[None]:
        """Any signal raises ``KeyboardInterrupt`` inside (nothing left to lose)."""
        self._abortable = True
        try:
            yield
        finally:
            self._abortable = False

    def _handle(self, signum, frame) -> None:
        self.count += 1
        self.signame = name = signal.Signals(signum).name
        if self._writing:
            _say(f"{name}: writing the run's files; they are finished first")
        elif self._abortable:
            raise KeyboardInterrupt
        elif self.saved:
            _say(f"{name}: the run is saved; finishing")
        elif self.count == 1:
            _say(f"{name}: stopping after this step and saving the run "
                 "(Ctrl-C twice more aborts without the final save)")
        elif self.count == 2:
            _say(f"{name}: already stopping; once more aborts without the final save")
        else:
            raise KeyboardInterrupt


def _say(message: str) -> None:
    """One line on stderr from a signal handler (``print`` could re-enter a busy stream)."""
    try:
        os.write(2, f"\n{message}\n".encode())
    except OSError:
        pass


#: The process's one signal state (the trainer installs it; file writes defer signals).
INTERRUPTS = Interrupts()


# --- output that survives a closed pipe or terminal ------------------------------------------
class PipeSafeStream:
    """``sys.stdout`` / ``sys.stderr`` whose writes never raise ``OSError``: once a write or
    flush fails (EPIPE: ``| tee`` or ``| head`` ended first; EIO: the terminal was closed) the
    stream's file descriptor is pointed at ``/dev/null`` and everything after it is dropped
    silently, so training, the final save and SB3's logger (which writes to ``sys.stdout``)
    go on. Everything else is the wrapped stream's."""

    def __init__(self, stream):
        self._stream = stream
        self.broken = False

    def _break(self) -> None:
        if self.broken:
            return
        self.broken = True
        try:  # the descriptor too: C-level writes and the flush at exit go nowhere
            devnull = os.open(os.devnull, os.O_WRONLY)
            try:
                os.dup2(devnull, self._stream.fileno())
            finally:
                os.close(devnull)
        except (OSError, ValueError, AttributeError):  # no descriptor (a test's capture)
            pass

    def write(self, text):
        if self.broken:
            return len(text)
        try:
            return self._stream.write(text)
        except OSError:
            self._break()
            return len(text)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def flush(self) -> None:
        if self.broken:
            return
        try:
            self._stream.flush()
        except OSError:
            self._break()

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextmanager
def pipe_safe_output() -> Iterator[None]:
    """``sys.stdout`` and ``sys.stderr`` as :class:`PipeSafeStream` inside (restored after;
    a broken descriptor stays on ``/dev/null``)."""
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = (s if isinstance(s, PipeSafeStream) or s is None
                              else PipeSafeStream(s) for s in saved)
    try:
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        sys.stdout, sys.stderr = saved
