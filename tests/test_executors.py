"""Serial, process-pool and Dask runs of the same graph give the same per-pair results."""

from __future__ import annotations

import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.executors import SerialExecutor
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


def test_process_pool_equals_serial(serial_run, tmp_path):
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
