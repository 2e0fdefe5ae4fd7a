"""The life of a ``tralign`` process that runs one command and ends with it.

``tralign.cli.main.program`` (the installed ``tralign`` program, ``python -m tralign.cli.main``)
calls :func:`own_process`; ``tralign.cli.main.main`` called inside another program (a test's
``main()``, a ``CliRunner``) does not, so the helpers below change nothing in a process that goes
on after the command (pytest's). A short command that imports much (``tralign report``: pandas, scipy.stats,
Jinja2, and matplotlib in its figure worker) spends a noticeable part of its time in the cyclic
garbage collector, which walks every object the imports left behind again and again, and in the
interpreter's teardown, which frees those objects one by one just before the process ends.
"""

from __future__ import annotations

import atexit
import gc
import os
import sys

_OWN = False


def own_process() -> None:
    """Declare that this process runs one command and then ends (only ``program`` does)."""
    global _OWN
    _OWN = True


def settle_imports() -> None:
    """Once the imports are done: freeze the objects they made (the collector then never walks
    them again, nor touches their pages in a forked worker, which then stay shared) and collect
    less often (a young generation of 20,000 objects, not 700). Nothing else changes: the objects
    stay alive as they would, and cycles are still collected."""
    if _OWN:
        gc.freeze()
        gc.set_threshold(20_000, 20, 20)


def end_now(code: int = 0) -> None:
    """End the process after the command's work is done: run the ``atexit`` handlers, flush
    stdout and stderr, and exit without the interpreter's teardown (freeing every object of
    every module, ~0.2-0.3 s of CPU after a report). Every file the command wrote is closed by
    then. Returns (doing nothing) in a process that is not only the command's."""
    if not _OWN:
        return
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said there anyway
            pass
    os._exit(code)
