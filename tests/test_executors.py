"""Serial, process-pool and Dask runs of the same graph give the same per-pair results."""

from __future__ import annotations

import multiprocessing
import subprocess
import sys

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
    monkeypatch.setattr(executors.DaskExecutor, "__init__", lambda self, address, jobs=2, threads=1, processes=True:
                        original(self, address, jobs=jobs, threads=threads, processes=False))
    report = evaluate([open_dataset(sample_path())], METHODS, tmp_path / "dask", jobs=2, dask="local")
    assert report.attempted == 20 and report.cache.images_prepared == 40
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
