"""The fuzz suite's sandbox and settings.

Every example runs its target (a function of ``fuzz_targets``, named by string) in one child
process, started once per session, whose address space is capped (RLIMIT_AS) and whose every
call has a time limit. A target that crashes the child (a segfault in C code), exhausts its
memory (MemoryError, or the kernel refusing a mapping) or runs past its time limit is a
failing example with that outcome, never a crashed or hung test run; the child is started
again for the next example.

Profiles (``TRALIGN_FUZZ``): ``fast`` (the default, part of ``make test``: a few examples
per input family, derandomized so CI sees the same examples every run) and ``long``
(``TRALIGN_FUZZ=long pytest -m fuzz``: 40 times as many, random, with Hypothesis's example
database so a failure found once is tried first next time).
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, settings

LONG = os.environ.get("TRALIGN_FUZZ", "fast") == "long"
MEMORY_BYTES = 6 << 30  # the child's whole address space: tralign, OpenCV and torch take ~1.5 GB of it, and every thread
# (OpenCV, OpenBLAS) reserves tens of MB it never uses; beyond this the child gets MemoryError, not the machine OOM
TIMEOUT_S = 60.0 if LONG else 30.0  # per example; a busy 2-core CI machine is slow


def fuzz_settings(fast: int, long_factor: int = 40) -> Any:
    """Hypothesis settings for a test that takes ``fast`` examples in the fast profile."""
    return settings(
        max_examples=fast * long_factor if LONG else fast,
        deadline=None,  # time is limited per example by the sandbox, which also stops a hang
        derandomize=not LONG,
        database=settings.default.database if LONG else None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
        print_blob=LONG,
    )


@dataclass
class Outcome:
    """How a target ended: ``ok`` (its value), ``tralign`` (a TralignError: its class and
    message), ``raised`` (any other exception: a bug), ``crash`` (the child died), ``hang``."""

    kind: str
    value: Any = None
    error: str = ""
    message: str = ""
    detail: str = ""

    def clean(self) -> bool:
        return self.kind in ("ok", "tralign")

    def __str__(self) -> str:
        return f"{self.kind}: {self.error} {self.message}\n{self.detail}"


def _serve(conn: Any, memory_bytes: int, scratch: str) -> None:  # pragma: no cover - runs in the child
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ["COLUMNS"] = "1000"
    import resource
    import tempfile

    # every file the targets write goes under the test session's temporary folder: never the
    # user's ~/.cache (Selective Search boxes), nor files left in /tmp
    os.makedirs(os.path.join(scratch, "cache"), exist_ok=True)
    os.makedirs(os.path.join(scratch, "tmp"), exist_ok=True)
    os.environ["TRALIGN_CACHE"] = os.path.join(scratch, "cache")
    os.environ["TMPDIR"] = tempfile.tempdir = os.path.join(scratch, "tmp")

    from fuzz import fuzz_targets  # imports tralign, OpenCV... before the cap
    from tralign.errors import TralignError

    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    while True:
        try:
            name, args = conn.recv()
        except EOFError:
            return
        try:
            value = getattr(fuzz_targets, name)(*args)
            reply = Outcome("ok", value)
        except TralignError as err:
            reply = Outcome("tralign", error=type(err).__name__, message=str(err))
        except BaseException as err:  # the property says this must not happen
            reply = Outcome("raised", error=type(err).__name__, message=str(err)[:2000], detail=traceback.format_exc()[-4000:])
        try:
            conn.send(reply)
        except Exception as err:  # a value that does not pickle: a bug of the target
            conn.send(Outcome("raised", error=type(err).__name__, message=f"reply does not pickle: {err}"))


class Sandbox:
    """A child process that runs targets under a memory cap and a time limit (see the module docstring)."""

    def __init__(self, scratch: str, memory_bytes: int = MEMORY_BYTES, timeout_s: float = TIMEOUT_S):
        self.scratch = scratch  # the child's TMPDIR and TRALIGN_CACHE live here
        self.memory_bytes = memory_bytes
        self.timeout_s = timeout_s
        self._context = multiprocessing.get_context("spawn")  # nothing of the test process's threads or state
        self._process: Any = None
        self._conn: Any = None
        self._fresh = False  # started, no call answered yet: the first call also waits for its imports
        self.restarts = 0

    def _start(self) -> None:
        parent, child = self._context.Pipe()
        # not a daemon: a target may start processes of its own (evaluate --jobs); they die with it
        self._process = self._context.Process(target=_serve, args=(child, self.memory_bytes, self.scratch))
        self._process.start()
        child.close()
        self._conn = parent
        self._fresh = True

    def run(self, name: str, *args: Any, timeout_s: float | None = None) -> Outcome:
        if self._process is None or not self._process.is_alive():
            self._start()
        self._conn.send((name, args))
        limit = (timeout_s or self.timeout_s) + (90 if self._fresh else 0)
        self._fresh = False
        try:
            ready = self._conn.poll(limit)
            if ready:
                return self._conn.recv()
        except (EOFError, OSError):  # the child closed its end: it is dying
            self._process.join(10)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(10)
            self._restart()
            return Outcome("hang", error=f"no answer within {limit:.0f} s")
        code = self._process.exitcode
        self._restart()
        return Outcome("crash", error=f"the child process died (exit code {code})")

    def _restart(self) -> None:
        self._process = None
        self.restarts += 1

    def close(self) -> None:
        if self._process is not None and self._process.is_alive():
            self._conn.close()
            self._process.join(5)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(5)


def sample_run(folder: Path, n_pairs: int, methods: list[str]) -> Path:
    """A finished run of ``methods`` on the first ``n_pairs`` pairs of the bundled sample, in ``folder/run``."""
    from dataclasses import replace

    from tralign.datasets import open_dataset, sample_path
    from tralign.evaluation.runner import evaluate

    ds = open_dataset(sample_path())
    evaluate([replace(ds, pairs=ds.pairs[:n_pairs])], methods, folder / "run")
    return folder / "run"
