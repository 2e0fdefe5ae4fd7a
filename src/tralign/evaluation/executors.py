"""Where an evaluation's tasks run: in this process, in a local process pool, or on Dask.

The task graph (:mod:`tralign.evaluation.graph`) is the same for all three (prepare each image
once, then compare pairs with the prepared images) and only submits tasks and waits for them
here, so the results do not depend on the executor. Results always come back to the driver, which
is the only writer of the run folder; on Dask, prepared images do not: they stay on the
worker that made them and go from worker to worker (see ``Executor.keeps_results``).

Worker processes of the pool die with the driver, even after ``kill -9`` of it: on Linux,
when the driver is their parent (``fork``, ``spawn``), through ``prctl(PR_SET_PDEATHSIG)``;
always (and as a second line) through a thread that polls the driver's pid.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from tralign.errors import ConfigError
from tralign.evaluation.options import ExecutionOptions

_PR_SET_PDEATHSIG = 1


class Executor(ABC):
    """Submit ``fn(*args)`` somewhere; be told when each submitted task has finished."""

    #: how many tasks can run at once
    workers: int = 1
    #: a task's result can stay where it was computed, and a future of it be an argument of
    #: later tasks (Dask): prepared images then never pass through the driver
    keeps_results: bool = False
    #: tasks run in this process, so they may be handed its objects (the methods it built)
    runs_here: bool = False
    #: a task whose worker process died can be submitted again (a restarted pool, a Dask worker its nanny restarted): see
    #: :class:`tralign.evaluation.graph.Scheduler`
    restartable: bool = False

    @abstractmethod
    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        """A future with ``.result()``."""

    def when_done(self, future: Any, callback: Callable[[Any], None]) -> None:
        """Call ``callback(future)`` once ``future`` is done (at once if it already is), from any thread."""
        future.add_done_callback(callback)

    def close(self) -> None:  # noqa: B027 - not abstract: an executor without workers has nothing to stop
        """Stop the workers, if any; tasks not started are dropped."""

    def stop_now(self) -> None:
        """Stop the workers without waiting for the tasks they run (an interrupted run throws their
        results away); :meth:`close` may still be called after it."""
        self.close()

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs each task at once, in this process (the default: timings stay undisturbed)."""

    runs_here = True

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args))
        except BaseException as err:
            if isinstance(err, KeyboardInterrupt):
                raise
            future.set_exception(err)
        return future


def max_workers() -> int:
    """The most threads per worker, and worker processes, a run may ask for: 4 per CPU (at
    least 16). More cannot be faster, and ``--threads 100000`` made OpenCV's pool hang."""
    return max(16, 4 * (os.cpu_count() or 1))


def check_parallelism(jobs: int, threads: int) -> None:
    """A ConfigError unless ``jobs`` and ``threads`` are whole numbers in ``1..max_workers()``."""
    limit = max_workers()
    for name, value in (("jobs", jobs), ("threads", threads)):
        if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= limit:
            raise ConfigError(f"{name} must be a whole number from 1 to {limit} (4 per CPU here), not {value!r}")


def pin_threads(threads: int) -> None:
    """Limit OpenCV (and torch, if a method has imported it) to ``threads`` threads in this process.

    torch is not imported here: that alone costs seconds and ~400 MB per process, which
    OpenCV-only methods never need. Methods that use torch call :func:`pin_torch_threads`
    when they import it (and ``OMP_NUM_THREADS``, set here, reaches it anyway).
    """
    import cv2  # here, not at the top: a process that only forks workers (a report's) never needs it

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


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters


def keep_freed_memory(mmap_bytes: int = 64 << 20, trim_bytes: int = 256 << 20) -> bool:
    """Let this process reuse the large blocks that preparing an image frees, instead of glibc
    giving them back to the kernel and faulting them in again for the next image.

    SIFT allocates and frees tens of MB per image. With glibc's adaptive defaults, a run in a
    process's main thread (the serial run, the pool's workers) often ended up unmapping them at
    every image: ~35,000 minor page faults and 10-25 % more time per SIFT image than the same
    work in a Dask worker's thread (~2,000 faults). Blocks up to ``mmap_bytes`` now come from the
    heap and up to ``trim_bytes`` of it stays mapped once free. The price is memory held, not
    returned: the growth benchmark's peak rose from 256-265 to 269-303 MB (docs/speed.md,
    section 4). Smaller bounds (``trim_bytes`` of 64 MB) brought the faults back. Linux with
    glibc only (elsewhere nothing changes); returns whether it applied. Run by every evaluation
    process (:func:`set_up_evaluation_process`), not by ``tralign.load_method``: a robot's own
    process keeps its allocator as it is.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, mmap_bytes)) and bool(mallopt(_M_TRIM_THRESHOLD, trim_bytes))


def set_up_evaluation_process(threads: int) -> None:
    """What every process that prepares and compares images does first, the driver of a serial
    run included: keep to ``threads`` threads, and reuse freed large blocks."""
    pin_threads(threads)
    keep_freed_memory()


def die_with_parent(parent_pid: int, poll_seconds: float = 0.5, use_prctl: bool = True) -> None:
    """Make this process exit when ``parent_pid`` goes away, however it went.

    ``parent_pid`` need not be the actual parent: a fork server's workers watch the driver,
    since the server itself lives as long as any of them does.
    """
    is_parent = os.getppid() == parent_pid
    if use_prctl and is_parent and sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def gone() -> bool:
        if is_parent:
            return os.getppid() != parent_pid
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:  # alive, someone else's: cannot be ours, but do not guess
            return False
        return False

    if gone():  # the parent died before the lines above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_seconds)
            if gone():
                os._exit(1)

    threading.Thread(target=watch, name="tralign-parent-watchdog", daemon=True).start()


def init_worker(threads: int, driver_pid: int) -> None:
    """What every worker process of tralign's pool does first: die with the driver, leave
    Ctrl-C to it, and :func:`set_up_evaluation_process`."""
    die_with_parent(driver_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker would inherit the driver's handler
    set_up_evaluation_process(threads)


def start_method(threads: int = 1) -> str:
    """How pool workers start: ``fork`` where that is safe, else ``forkserver``, else ``spawn``.

    A forked worker starts in milliseconds with everything already imported; a spawned one
    re-imports the driver's main module (the whole command line, ~1.4 s), which made
    ``--jobs 2`` barely faster than one job on short runs. Forking is safe only while the
    driver runs no other thread (a lock held by one is never released in the child), has not
    started torch's thread pools, and the workers stay single-threaded (so they never touch
    an OpenCV or BLAS pool inherited from the driver); Linux only (macOS frameworks forbid it).
    Otherwise a fork server, which imports the main module once and forks clean workers from it.
    ``TRALIGN_START_METHOD`` (fork, forkserver or spawn) overrides the choice.
    """
    import multiprocessing

    available = multiprocessing.get_all_start_methods()
    forced = os.environ.get("TRALIGN_START_METHOD")
    if forced:
        if forced not in available:
            raise ConfigError(f"TRALIGN_START_METHOD={forced!r}: this platform offers {', '.join(available)}")
        return forced
    if (
        sys.platform.startswith("linux")
        and "fork" in available
        and threads == 1
        and threading.active_count() == 1
        and "torch" not in sys.modules
    ):
        return "fork"
    return "forkserver" if "forkserver" in available else "spawn"


class PoolExecutor(Executor):
    """``jobs`` worker processes on this machine, started as :func:`start_method` says."""

    #: a worker that dies (the OOM killer) breaks the pool; a new one is started for the next task
    restartable = True

    def __init__(self, jobs: int, threads: int = 1, method: str | None = None):
        from multiprocessing import get_context

        self.workers = jobs
        # One BLAS/OpenMP thread pool per worker from the start: set before the children import numpy.
        os.environ.setdefault("OMP_NUM_THREADS", str(threads))
        os.environ.setdefault("OPENBLAS_NUM_THREADS", str(threads))
        self.method = method or start_method(threads)
        context = get_context(self.method)
        if self.method == "forkserver":
            context.set_forkserver_preload(["__main__", "tralign.evaluation.tasks"])
        self._new_pool = lambda: ProcessPoolExecutor(
            jobs, mp_context=context, initializer=init_worker, initargs=(threads, os.getpid())
        )
        self._pool = self._new_pool()
        self.restarts = 0

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        from concurrent.futures.process import BrokenProcessPool

        try:
            return self._pool.submit(fn, *args)
        except BrokenProcessPool:  # a worker died: every task it had failed with this; start afresh
            # wait=True: the broken pool's threads are gone before the new pool forks its workers
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = self._new_pool()
            self.restarts += 1
            return self._pool.submit(fn, *args)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    def stop_now(self) -> None:
        # Without this the interpreter's exit waited for every task in flight (a chunk of large
        # images: many seconds after "interrupted" was printed), and a Ctrl-C in that wait ended
        # the process with a traceback. concurrent.futures lists its workers only in a private
        # attribute (Python 3.14 adds terminate_workers()).
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()  # SIGTERM: a worker has the default handler (init_worker)
        for process in processes:
            process.join(timeout=10)


#: Dask settings of the cluster that ``--dask local`` starts (a remote cluster keeps its own).
#: Its scheduler, nannies and workers share this machine's cores with the tasks, so their
#: background timers are slowed to what a run without a dashboard needs: each one wakes an
#: event loop that takes the GIL from a task thread. An idle 2-worker cluster used 0.08 s of
#: CPU per second with the defaults and 0.02 s with these (docs/speed.md).
LOCAL_CONFIG = {
    "distributed.worker.profile.enabled": False,  # stack samples 100 times a second, for the dashboard only
    "distributed.admin.tick.interval": "500ms",  # event-loop lag check, 50 times a second; it warns after 3 s
    "distributed.worker.memory.monitor-interval": "500ms",  # pause / spill / restart reacts within 0.5 s, not 0.1 s
}


def connect_dask(client_class: Any, address: str) -> Any:
    """A Dask client of the scheduler at ``address``, or a ConfigError that names the address:
    ``--dask nonsense`` (not an address) or a scheduler that does not answer."""
    if not isinstance(address, str) or ("://" not in address and ":" not in address):
        raise ConfigError(f"--dask {address!r}: give 'local' or a scheduler address such as tcp://host:8786")
    try:
        return client_class(address, timeout="20s")
    except (OSError, ValueError, TypeError, TimeoutError) as err:
        raise ConfigError(f"--dask {address!r}: cannot reach a Dask scheduler there ({type(err).__name__}: {err})") from None


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster: ``address`` of a scheduler, or ``"local"``.

    ``"local"`` starts a ``LocalCluster`` of ``jobs`` single-threaded workers (processes,
    or threads of this process with ``processes=False``) and stops it on close. Every
    worker must see the data at the paths the driver uses (a shared file system).
    """

    keeps_results = True
    #: a task whose worker died is re-run by Dask itself (``allowed-failures`` times) before it
    #: is a KilledWorker; submitted again by parts, one at a time, the parts that do not kill a
    #: worker succeed (a batch of images is lost whole with one bad image in it)
    restartable = True

    def __init__(self, address: str, jobs: int = 2, threads: int = 1, processes: bool = True):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--dask needs the 'distributed' package: pip install 'tralign[cluster]'") from None
        self._cluster = None
        self._config: Any = None
        self.method = ""
        if address == "local":
            import dask

            # The workers start as the pool's do (see start_method): a forked worker is ready in
            # ~0.1 s, a spawned one re-imports tralign and distributed (~1.5 s on two cores),
            # which was a fifth of a 330-pair run. Decided before the cluster starts its threads.
            self.method = start_method(threads) if processes else ""
            # Set until close, not only while the cluster starts: a nanny reads both when it
            # restarts a worker that died (which otherwise came back spawned, with the defaults).
            self._config = dask.config.set(LOCAL_CONFIG | {"distributed.worker.multiprocessing-method": self.method or "spawn"})
            try:
                self._cluster = LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=processes, dashboard_address=None, silence_logs=40
                )
                self._client = Client(self._cluster)
            except BaseException:
                self._config.__exit__(None, None, None)
                raise
        else:
            self._client = connect_dask(Client, address)
        # a plug-in, not client.run: a worker started later (one its nanny restarted) runs it too
        self._client.register_plugin(_set_up_plugin(threads), name=_SET_UP_PLUGIN)
        self.workers = max(1, sum(self._client.nthreads().values()))

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self._client.submit(fn, *args, pure=False)

    def close(self) -> None:
        if self._cluster is None:  # a cluster of others': its later workers are not ours to set up
            try:
                self._client.unregister_worker_plugin(_SET_UP_PLUGIN)
            except Exception:  # the scheduler went away: nothing left to undo
                pass
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()
        if self._config is not None:
            self._config.__exit__(None, None, None)  # the caller's Dask settings as they were
            self._config = None


_SET_UP_PLUGIN = "tralign-set-up-evaluation"


def _set_up_plugin(threads: int) -> Any:
    """A Dask worker plug-in that runs :func:`set_up_evaluation_process` on every worker of the
    cluster, those that join or are restarted later included."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class SetUpEvaluation(WorkerPlugin):
        def __init__(self, threads: int):
            self.threads = threads

        def setup(self, worker: Any) -> None:
            set_up_evaluation_process(self.threads)

    return SetUpEvaluation(threads)


def make_executor(options: ExecutionOptions) -> Executor:
    """Dask where ``options.dask`` names a cluster, a pool of ``options.jobs`` workers, or this process."""
    if options.dask:
        return DaskExecutor(options.dask, jobs=max(options.jobs, 1), threads=options.threads)
    if options.jobs > 1:
        return PoolExecutor(options.jobs, options.threads)
    return SerialExecutor()
