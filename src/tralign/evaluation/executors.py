"""Where an evaluation's tasks run: in this process, in a local process pool, or on Dask.

The runner builds the same two-stage work for all three (prepare each image once, then
compare pairs with the prepared images) and only submits tasks and waits for them here, so
the results do not depend on the executor. Results always come back to the driver, which
is the only writer of the run folder.

Worker processes of the pool die with their parent, even after ``kill -9`` of it: on Linux
through ``prctl(PR_SET_PDEATHSIG)``, elsewhere (and as a second line) through a thread that
polls the parent's pid.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import as_completed as futures_as_completed
from typing import Any

import cv2

from tralign.errors import ConfigError

_PR_SET_PDEATHSIG = 1


class Executor(ABC):
    """Submit ``fn(*args)`` somewhere; collect the submitted tasks as they finish."""

    #: how many tasks can run at once
    workers: int = 1
    name: str = ""

    @abstractmethod
    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        """A future with ``.result()``."""

    def as_completed(self, futures: Iterable[Any]) -> Iterator[Any]:
        """The futures, each as soon as it is done."""
        return futures_as_completed(list(futures))

    def close(self) -> None:
        pass

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs each task at once, in this process (the default: timings stay undisturbed)."""

    name = "serial"

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except BaseException as err:  # noqa: BLE001 - delivered through the future, like the pools do
            if isinstance(err, KeyboardInterrupt):
                raise
            future.set_exception(err)
        return future


def pin_threads(threads: int) -> None:
    """Limit OpenCV (and torch, if a method has imported it) to ``threads`` threads in this process.

    torch is not imported here: that alone costs seconds and ~400 MB per process, which
    OpenCV-only methods never need. Methods that use torch call :func:`pin_torch_threads`
    when they import it (and ``OMP_NUM_THREADS``, set here, reaches it anyway).
    """
    cv2.setNumThreads(threads)
    os.environ["OMP_NUM_THREADS"] = str(threads)
    try:  # numpy's BLAS (the matching GEMM): its pool is already started, so limit it in place
        from threadpoolctl import threadpool_limits
    except ImportError:
        pass
    else:
        threadpool_limits(threads, user_api="blas")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(threads)


def die_with_parent(parent_pid: int, poll_seconds: float = 0.5, use_prctl: bool = True) -> None:
    """Make this process exit when ``parent_pid`` goes away, however it went."""
    if use_prctl and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_seconds)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="tralign-parent-watchdog", daemon=True).start()


def _init_pool_worker(threads: int, parent_pid: int) -> None:
    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    pin_threads(threads)


class PoolExecutor(Executor):
    """``jobs`` spawned worker processes on this machine."""

    name = "process-pool"

    def __init__(self, jobs: int, threads: int = 1):
        from multiprocessing import get_context

        self.workers = jobs
        # One BLAS/OpenMP thread pool per worker from the start: set before the children import numpy.
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))
        os.environ.setdefault("OPENBLAS_NUM_THREADS", str(threads))
        # spawn, not fork: forking a process that already started torch/OpenCV threads can hang.
        self._pool = ProcessPoolExecutor(
            jobs, mp_context=get_context("spawn"), initializer=_init_pool_worker, initargs=(threads, os.getpid())
        )

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        return self._pool.submit(fn, *args)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster: ``address`` of a scheduler, or ``"local"``.

    ``"local"`` starts a ``LocalCluster`` of ``jobs`` single-threaded workers (processes,
    or threads of this process with ``processes=False``) and stops it on close. Every
    worker must see the data at the paths the driver uses (a shared file system).
    """

    name = "dask"

    def __init__(self, address: str, jobs: int = 2, threads: int = 1, processes: bool = True):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--dask needs the 'distributed' package: pip install 'tralign[cluster]'") from None
        self._cluster = None
        if address == "local":
            self._cluster = LocalCluster(
                n_workers=jobs, threads_per_worker=1, processes=processes, dashboard_address=None, silence_logs=40
            )
            self._client = Client(self._cluster)
        else:
            self._client = Client(address)
        self._client.run(pin_threads, threads)
        self.workers = max(1, sum(self._client.nthreads().values()))
        self.address = address

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self._client.submit(fn, *args, pure=False)

    def as_completed(self, futures: Iterable[Any]) -> Iterator[Any]:
        from distributed import as_completed

        return iter(as_completed(list(futures)))

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def make_executor(jobs: int = 1, threads: int = 1, dask: str | None = None) -> Executor:
    if dask:
        return DaskExecutor(dask, jobs=max(jobs, 1), threads=threads)
    if jobs > 1:
        return PoolExecutor(jobs, threads)
    return SerialExecutor()
