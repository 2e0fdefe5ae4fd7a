"""How a run takes Ctrl-C (SIGINT) and SIGTERM: :func:`guarded`.

Python raises ``KeyboardInterrupt`` between any two bytecodes. Landing inside the few lines that
hand a row to the writer and count it, the interrupt left a row on disk that the run had not
counted (``interrupted: 2 pairs saved`` with 3 there), or, in the middle of a flush, rows written
that the final flush wrote again. Landing in the shutdown of a ``--jobs`` run (a second Ctrl-C),
it cut the pool's shutdown short and the driver waited forever for workers nobody stopped, with
no message. So a run's signals go through one :class:`Interrupts`:

* outside :meth:`Interrupts.deferred` sections, SIGINT raises ``KeyboardInterrupt`` and SIGTERM
  :class:`Terminated` (one of them), as before: a long computation stops at once;
* inside one (a row added and counted, a flush), the signal waits for the section's end;
* once the run has begun to stop (:meth:`Interrupts.stop`), a later signal is only counted
  (:attr:`Interrupts.while_stopping`): the shutdown, which writes the rows not yet written, ends
  whatever the user presses, and the run's message says what was kept;
* except the third Ctrl-C (:data:`FORCED_EXIT_AT`) while the run stops: a stop that hangs could
  only be ended by ``kill -9``. The process exits at once (status 130, no clean-up) with one line
  saying so: what was written is kept (each part is written whole, then renamed; the lock is the
  kernel's and goes with the process), the rows not yet written are computed again on resume.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: the signals a run takes as an interrupt
SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: the Ctrl-C (SIGINT) that ends a stopping run at once: the first stops it, the second is counted
FORCED_EXIT_AT = 3

FORCED_EXIT_MESSAGE = (
    "tralign: third Ctrl-C: exiting at once without waiting for the run to stop; the results already written "
    "are kept and the same command resumes the run (the rows not yet written are computed again)"
)


class Terminated(KeyboardInterrupt):
    """SIGTERM turned into an interrupt so the same flush-and-stop path runs."""


def _interrupt(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


class Interrupts:
    """The signal state of one run (see the module's text); inactive where no handler can be
    set (a thread other than the main one, which never receives a signal anyway)."""

    def __init__(self, active: bool = False):
        self.active = active
        self.stopping = False
        #: signals that came while the run was already stopping
        self.while_stopping = 0
        #: Ctrl-Cs (SIGINT) received, the one that stopped the run included
        self.ctrl_c = 0
        self._depth = 0
        self._pending: int | None = None

    def on_signal(self, signum: int, frame: Any) -> None:
        if signum == signal.SIGINT:
            self.ctrl_c += 1
        if self.stopping:
            self.while_stopping += 1
            if signum == signal.SIGINT and self.ctrl_c >= FORCED_EXIT_AT:
                _exit_at_once()
        elif self._depth:
            self._pending = self._pending or signum
        else:
            raise _interrupt(signum)

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """A section no signal cuts short; one that came meanwhile is raised at its end."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if not self._depth and self._pending is not None:
            signum, self._pending = self._pending, None
            if not self.stopping:
                raise _interrupt(signum)

    def stop(self) -> None:
        """The run is stopping: from now on a signal is counted, never raised."""
        self.stopping = True


def _exit_at_once() -> None:
    """End the process now, from the signal handler: nothing that may hang runs (no ``finally``, no
    flush, no pool shutdown; the workers watch the driver and end with it). ``os.write``: the
    interrupted code may hold the lock of a buffered stream."""
    show_cursor = "\x1b[?25h" if os.isatty(2) else ""  # a progress bar hid it
    try:
        os.write(2, f"{show_cursor}\n{FORCED_EXIT_MESSAGE}\n".encode())
    finally:
        os._exit(130)


_current: Interrupts | None = None


@contextmanager
def guarded() -> Iterator[Interrupts]:
    """This process's SIGINT and SIGTERM go to one :class:`Interrupts` while inside; nested, the
    outer one's (the CLI's, around its run and its message) is used, so a signal after the run
    stopped is still only counted. A signal the caller ignores (``SIG_IGN``, e.g. SIGINT of a
    background job started by a non-interactive shell) stays ignored."""
    global _current
    if _current is not None:
        yield _current
        return
    if threading.current_thread() is not threading.main_thread():
        yield Interrupts()
        return
    guard = Interrupts(active=True)
    previous = {sig: signal.getsignal(sig) for sig in SIGNALS}
    installed = []
    try:
        for sig in SIGNALS:
            if previous[sig] is not signal.SIG_IGN:
                signal.signal(sig, guard.on_signal)
                installed.append(sig)
        _current = guard
        yield guard
    finally:
        guard.stop()  # a signal while the handlers are put back must not cut that short
        _current = None
        for sig in installed:
            signal.signal(sig, previous[sig])
