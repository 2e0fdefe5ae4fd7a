"""The report's figure worker: the same files as drawn in process, clear errors when it fails or dies."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from test_report import _abstainer_run, _confident_run, _files
from tralign.cli.main import app
from tralign.errors import ConfigError, TralignError
from tralign.reporting import report, worker


@pytest.fixture
def started(monkeypatch):
    """Forking allowed even where earlier tests left torch imported (the worker never uses it);
    the workers that FigureWorker.start returned are collected."""
    monkeypatch.setenv("TRALIGN_START_METHOD", "fork")
    workers = []
    start = worker.FigureWorker.start.__func__

    def spy(cls, *args):
        child = start(cls, *args)
        workers.append(child)
        return child

    monkeypatch.setattr(worker.FigureWorker, "start", classmethod(spy))
    return workers


def test_figures_drawn_in_a_worker_are_the_same_files(tmp_path, started):
    run = _confident_run(tmp_path)
    report.build_report(run, tmp_path / "serial", match_views=False, n_resamples=99, jobs=1)
    assert started == []  # --jobs 1: everything in this process
    seen = []
    report.build_report(
        run, tmp_path / "parallel", match_views=False, n_resamples=99, jobs=2, progress=lambda d, t, w: seen.append((d, t))
    )
    (child,) = started
    assert child is not None and child.process.exitcode == 0  # drawn there, and reaped
    serial, parallel = _files(tmp_path / "serial"), _files(tmp_path / "parallel")
    assert sorted(serial) == sorted(parallel)
    assert len([f for f in serial if f.endswith(".png")]) == len([f for f in serial if f.endswith(".svg")]) == 10
    assert [f for f in serial if serial[f] != parallel[f]] == []  # PNG, SVG, page, Markdown and LaTeX byte for byte
    assert [d for d, _ in seen] == list(range(1, len(seen) + 1)) and {t for _, t in seen} == {len(seen)}


def test_cli_report_jobs_1_draws_the_figures_in_process(tmp_path, started):
    run = _abstainer_run(tmp_path)
    res = CliRunner().invoke(
        app, ["report", str(run), "-o", str(tmp_path / "out"), "--no-match-views", "--jobs", "1", "--resamples", "99"]
    )
    assert res.exit_code == 0, res.output
    assert started == [] and len(list((tmp_path / "out" / "figures").glob("*.png"))) == 4
    assert "--jobs" in CliRunner().invoke(app, ["report", "--help"]).output


def test_a_failing_figure_worker_raises_a_clear_error(tmp_path, started, monkeypatch):
    run = _abstainer_run(tmp_path)

    def no_fonts(*args):
        raise RuntimeError("no fonts here")

    monkeypatch.setattr(worker, "dataset_figures", no_fonts)  # the forked worker calls it, not this process
    with pytest.raises(TralignError, match="failed in the worker process: RuntimeError: no fonts here") as err:
        report.build_report(run, tmp_path / "r", match_views=False, n_resamples=99, by=(), jobs=2)
    assert "no_fonts" in str(err.value.__cause__)  # the worker's traceback
    assert started[0] is not None and not started[0].process.is_alive()


def test_a_killed_figure_worker_does_not_hang_the_report(tmp_path, started, monkeypatch):
    import os
    import signal

    run = _abstainer_run(tmp_path)
    monkeypatch.setattr(worker, "dataset_figures", lambda *args: os.kill(os.getpid(), signal.SIGKILL))
    with pytest.raises(TralignError, match=r"figure worker process \(pid \d+\) was killed by SIGKILL.*--jobs 1"):
        report.build_report(run, tmp_path / "r", match_views=False, n_resamples=99, by=(), jobs=2)


def test_report_jobs_default_follows_the_cores_this_process_may_use(monkeypatch):
    monkeypatch.setattr(worker.os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert worker.report_jobs() == 1
    monkeypatch.setattr(worker.os, "sched_getaffinity", lambda pid: {0, 3}, raising=False)
    assert worker.report_jobs() == 2 and worker.report_jobs(1) == 1 and worker.report_jobs(4) == 4
    with pytest.raises(ConfigError):
        worker.report_jobs(0)
