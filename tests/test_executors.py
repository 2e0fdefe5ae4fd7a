"""Serial, process-pool and Dask runs of the same graph give the same per-pair results."""

from __future__ import annotations

import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import types

import numpy as np
import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.errors import ConfigError
from tralign.evaluation.executors import SerialExecutor, start_method
from tralign.evaluation.runner import evaluate, load_results

COMPARED = ["dataset", "method", "pair_id", "status", "reason", "estimate", "abs_error", "matches", "inliers", "score"]
METHODS = ["star-brief", "ncc"]


def _rows(run):
    return load_results(run).sort_values(["method", "pair_id"])[COMPARED].reset_index(drop=True)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("serial") / "run"
    report = evaluate([open_dataset(sample_path())], METHODS, run)
    assert report.attempted == 20
    return run


@pytest.mark.parametrize("start", [None, *multiprocessing.get_all_start_methods()])
def test_process_pool_equals_serial(serial_run, tmp_path, monkeypatch, start):
    if start:
        monkeypatch.setenv("TRALIGN_START_METHOD", start)
    report = evaluate([open_dataset(sample_path())], METHODS, tmp_path / "pool", jobs=2)
    assert report.attempted == 20 and report.cache.images_prepared == 40  # each image once per method
    assert _rows(tmp_path / "pool").equals(_rows(serial_run))


def test_dask_local_cluster_equals_serial(serial_run, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import tralign.evaluation.executors as executors

    # Two thread workers in this process: starts in a second, same code path as processes.
    original = executors.DaskExecutor.__init__
    monkeypatch.setattr(
        executors.DaskExecutor,
        "__init__",
        lambda self, address, jobs=2, threads=1, processes=True: original(
            self, address, jobs=jobs, threads=threads, processes=False
        ),
    )
    report = evaluate([open_dataset(sample_path())], METHODS, tmp_path / "dask", jobs=2, dask="local")
    assert report.attempted == 20 and report.cache.images_prepared == 40
    assert _rows(tmp_path / "dask").equals(_rows(serial_run))


def test_dask_keeps_prepared_images_on_the_workers(serial_run, tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import tralign.evaluation.executors as executors
    from tralign.evaluation import remote, tasks
    from tralign.evaluation.cache import MemoryCache

    original = executors.DaskExecutor.__init__
    monkeypatch.setattr(
        executors.DaskExecutor,
        "__init__",
        lambda self, address, jobs=2, threads=1, processes=True: original(
            self, address, jobs=jobs, threads=threads, processes=False
        ),
    )
    kept: list[object] = []
    put = MemoryCache.put
    monkeypatch.setattr(MemoryCache, "put", lambda self, key, value: kept.append(value) or put(self, key, value))
    report = evaluate([open_dataset(sample_path())], METHODS, tmp_path / "dask", jobs=2, dask="local")
    # the driver holds futures of prepared images (and failures, which are small), never their features
    assert len(kept) >= 40 and all(isinstance(v, remote.RemoteImage | tasks.FailedImage) for v in kept)
    assert report.cache.images_prepared == 40
    assert _rows(tmp_path / "dask").equals(_rows(serial_run))
    # what the driver is told of a batch: no features, their size, failures as they are
    failed = tasks.FailedImage("error", "cannot read image")
    described = remote.describe_batch([tasks.PreparedImage(np.zeros((100, 32), np.uint8), 2.5), failed])
    assert described == [(tasks.PreparedImage(None, 2.5), 3200), (failed, 0)]


@pytest.mark.slow  # starts a local cluster of two processes
def test_dask_local_processes_start_as_the_pool_does_with_quiet_timers_and_equal_serial(serial_run, tmp_path):
    pytest.importorskip("distributed")
    code = (
        "import sys\n"
        "from tralign.datasets import open_dataset, sample_path\n"
        "from tralign.evaluation import executors\n"
        "from tralign.evaluation.runner import evaluate\n"
        "expected = executors.start_method(1)\n"
        "made = []\n"
        "class Recorded(executors.DaskExecutor):\n"
        "    def __init__(self, *a, **k):\n"
        "        super().__init__(*a, **k)\n"
        "        timers = self._client.run(lambda dask_worker: ('profile' in dask_worker.periodic_callbacks,\n"
        "                                                       dask_worker.periodic_callbacks['tick'].callback_time))\n"
        "        made.append((self.method, any(p for p, _ in timers.values()), max(t for _, t in timers.values())))\n"
        "executors.DaskExecutor = Recorded\n"
        "if __name__ == '__main__':\n"
        f"    evaluate([open_dataset(sample_path())], {METHODS!r}, {str(tmp_path / 'dask')!r}, jobs=2, dask='local')\n"
        "    print(expected, *made[0])\n"
    )
    script = tmp_path / "run_dask.py"
    script.write_text(code)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    expected, used, profiling, tick_ms = out.stdout.split()[-4:]
    assert used == expected
    # no dashboard: no statistical profiler, and slow timers, taking the GIL from the task threads
    assert profiling == "False" and float(tick_ms) == 500
    assert _rows(tmp_path / "dask").equals(_rows(serial_run))


def test_serial_executor_delivers_errors_through_the_future():
    future = SerialExecutor().submit(lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        future.result()


def _start_method_in_fresh_process(setup: str) -> str:
    code = f"{setup}\nfrom tralign.evaluation.executors import start_method\nprint(start_method(1))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork is chosen on Linux only")
def test_workers_fork_only_while_that_is_safe(monkeypatch):
    monkeypatch.delenv("TRALIGN_START_METHOD", raising=False)
    assert _start_method_in_fresh_process("") == "fork"
    # another thread alive (it might hold a lock the child would inherit locked), or torch loaded
    thread = "import threading, time\nthreading.Thread(target=time.sleep, args=(5,), daemon=True).start()"
    assert _start_method_in_fresh_process(thread) == "forkserver"
    assert _start_method_in_fresh_process("import sys, types\nsys.modules['torch'] = types.ModuleType('torch')") == "forkserver"
    assert start_method(threads=2) != "fork"  # workers with thread pools of their own


def test_start_method_can_be_forced_and_is_checked(monkeypatch):
    monkeypatch.setenv("TRALIGN_START_METHOD", "spawn")
    assert start_method() == "spawn"
    monkeypatch.setenv("TRALIGN_START_METHOD", "teleport")
    with pytest.raises(ConfigError, match="TRALIGN_START_METHOD"):
        start_method()


_FAULTS_OF_REUSED_BLOCKS = """
import ctypes, resource, sys
from tralign.evaluation.executors import keep_freed_memory
if sys.argv[1] == "tuned":
    assert keep_freed_memory()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
size, faults = 40 << 20, []
for _ in range(6):  # a 40 MB buffer written, freed and allocated again, as a detector's per image
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    libc.free(block)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(min(faults[2:]))
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_keep_freed_memory_lets_a_process_reuse_large_blocks_without_faulting_them_in_again():
    def faults(mode: str) -> int:
        out = subprocess.run(
            [sys.executable, "-c", _FAULTS_OF_REUSED_BLOCKS, mode], capture_output=True, text=True, check=False, timeout=120
        )
        assert out.returncode == 0, out.stderr[-2000:]
        return int(out.stdout.split()[-1])

    pages = (40 << 20) // 4096
    assert faults("default") > pages // 2  # glibc maps a block this large anew at every allocation
    assert faults("tuned") < pages // 20  # kept in the heap and reused


def _worker_state() -> tuple[int, int, bool]:
    import cv2

    return os.getpid(), cv2.getNumThreads(), "tralign_test_fork_marker" in sys.modules


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers and SIGKILL: Linux")
def test_a_dask_worker_restarted_after_it_died_starts_as_the_first_one_did(monkeypatch):
    """The nanny restarts a dead worker by the start method and settings in force at that time:
    they were set only while the cluster started, so the new worker was spawned (without what
    the driver registered: a plug-in's methods) with OpenCV on every core, whatever --threads."""
    pytest.importorskip("distributed")
    from tralign.evaluation.executors import DaskExecutor

    monkeypatch.setenv("TRALIGN_START_METHOD", "fork")
    monkeypatch.setitem(sys.modules, "tralign_test_fork_marker", types.ModuleType("tralign_test_fork_marker"))
    executor = DaskExecutor("local", jobs=1, threads=1)
    try:
        first = executor.submit(_worker_state).result(timeout=60)
        os.kill(first[0], signal.SIGKILL)
        again = executor.submit(_worker_state).result(timeout=60)  # run by the restarted worker
    finally:
        executor.close()
    assert first[1:] == (1, True)
    assert again[0] != first[0] and again[1:] == (1, True)


def _sleep(seconds: float) -> float:
    import time

    time.sleep(seconds)
    return seconds


@pytest.mark.slow  # starts worker processes
def test_stop_now_ends_the_workers_without_waiting_for_their_tasks():
    # an interrupted run closed the pool without waiting, but the interpreter's exit then waited for
    # every task in flight, and a Ctrl-C in that wait ended the process with a traceback
    from tralign.evaluation.executors import PoolExecutor

    executor = PoolExecutor(2)
    futures = [executor.submit(_sleep, 60) for _ in range(3)]
    processes = list(executor._pool._processes.values())
    assert processes
    import time

    started = time.monotonic()
    executor.stop_now()
    assert time.monotonic() - started < 30  # the tasks sleep 60 s: nothing waited for them
    from multiprocessing.connection import wait

    # A worker has ended when its sentinel is ready or its exit code is known: either alone is not enough,
    # as the pool's own thread may reap a worker first (is_alive() then said True) and, in CI, one sentinel of
    # two ended workers was not yet ready at timeout=0 while both showed exitcode=-SIGTERM.
    ready = set(wait([process.sentinel for process in processes], timeout=5))
    assert all(process.sentinel in ready or process.exitcode is not None for process in processes)

    # cancelled, or failed with the pool (set by its manager thread, soon): none is left waiting for a minute
    deadline = time.monotonic() + 30
    while not all(future.done() for future in futures) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(future.done() for future in futures)
    executor.close()
