"""The report's figure worker: a forked child that draws the data sets' figures while the parent
computes the tables (:class:`FigureWorker`), and how many processes a report uses (:func:`report_jobs`).

The figures come back over a pipe as :class:`~tralign.reporting.views.FigureItem` lists; the
files are the same as when the parent draws them itself.
"""

from __future__ import annotations

import os
import signal
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import pandas as pd

from tralign.errors import ConfigError, TralignError
from tralign.reporting.views import FigureItem, dataset_figures

if TYPE_CHECKING:
    from tralign.reporting.robustness_report import Resampling


def report_jobs(jobs: int | None = None) -> int:
    """Processes a report is built with: ``jobs``, or by default 2 where this process may run
    on more than one core (its CPU affinity, which a container or ``taskset`` narrows), else 1."""
    if jobs is None:
        try:
            cores = len(os.sched_getaffinity(0))
        except AttributeError:  # not Linux
            cores = os.cpu_count() or 1
        return 2 if cores > 1 else 1
    if jobs < 1:
        raise ConfigError(f"jobs must be at least 1, not {jobs}")
    return jobs


class _WorkerTraceback(Exception):
    """The figure worker's traceback, as the cause of the error raised here."""

    def __init__(self, text: str):
        super().__init__(text)
        self.text = text

    def __str__(self) -> str:
        return f'\n"""\n{self.text}"""'


def _init_worker(parent_pid: int) -> None:
    """What :func:`tralign.evaluation.executors.init_worker` does for an evaluation worker, less
    OpenCV: die with the parent, leave Ctrl-C to it, one BLAS thread. Figures never use OpenCV,
    and importing it here (to pin its threads) would cost the report's longer half ~40-90 ms."""
    from tralign.evaluation.executors import die_with_parent

    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker would inherit the parent's handler
    os.environ["OMP_NUM_THREADS"] = "1"
    try:  # numpy's BLAS pool, inherited from the parent: one thread, as in every worker
        from threadpoolctl import threadpool_limits
    except ImportError:
        pass
    else:
        threadpool_limits(1, user_api="blas")


def _draw_in_worker(
    conn: Any,
    parent_pid: int,
    results: pd.DataFrame,
    datasets: list[Any],
    fig_dir: Path,
    threshold: float,
    resampling: Resampling | None,
) -> None:
    try:
        _init_worker(parent_pid)
        figs, notes = dataset_figures(results, datasets, fig_dir, threshold, lambda what: conn.send(("step", what)), resampling)
        conn.send(("done", figs, notes))
    except BaseException as err:
        conn.send(("error", f"{type(err).__name__}: {err}", traceback.format_exc()))
    finally:
        conn.close()


class FigureWorker:
    """A forked child that draws the data sets' figures (:func:`dataset_figures`) while this
    process computes the tables: the two halves of a report take about as long, and each has a
    slow import of its own (matplotlib there, scipy.stats here) that the other never pays.

    It starts only where forking is safe (:func:`tralign.evaluation.executors.start_method`):
    a fresh interpreter would spend about as long importing tralign as the figures take to
    draw, so where fork is unsafe the figures are drawn in this process instead.
    The child dies with this process (``init_worker``); if it dies first, or fails,
    :meth:`result` raises a :class:`TralignError` that says so instead of waiting.
    """

    def __init__(self, process: Any, conn: Any):
        self.process = process
        self._conn = conn
        self._outcome: tuple[Any, ...] | None = None

    @classmethod
    def start(
        cls,
        results: pd.DataFrame,
        datasets: list[Any],
        fig_dir: Path,
        threshold: float,
        resampling: Resampling | None = None,
    ) -> FigureWorker | None:
        """The running worker, or None where it cannot fork (the caller then draws the figures itself)."""
        import multiprocessing

        from tralign.evaluation.executors import start_method

        if start_method(1) != "fork":
            return None
        context = multiprocessing.get_context("fork")
        receiver, sender = context.Pipe(duplex=False)
        process = context.Process(
            target=_draw_in_worker,
            args=(sender, os.getpid(), results, datasets, fig_dir, threshold, resampling),
            name="tralign-report-figures",
            daemon=True,
        )
        try:
            process.start()
        except OSError:  # no process to be had (a limit on processes, or memory): draw them here
            receiver.close()
            return None
        finally:
            sender.close()  # the child's copy is its own: end of file here once the child is gone
        return cls(process, receiver)

    def poll(self, step: Callable[[str], None]) -> None:
        """Pass on the progress the worker has reported so far, without waiting."""
        while self._outcome is None and self._conn.poll():
            self._receive(step)

    def result(self, step: Callable[[str], None]) -> tuple[list[tuple[str, list[FigureItem]]], list[str]]:
        """Wait for the figures (passing on progress); what :func:`dataset_figures` returned there."""
        from multiprocessing.connection import wait

        while self._outcome is None:
            wait([self._conn, self.process.sentinel])
            if self._conn.poll():  # also true at end of file, which _receive reports
                self._receive(step)
            elif not self.process.is_alive():
                self._died()
        if self._outcome[0] == "error":
            raise TralignError(f"drawing the figures failed in the worker process: {self._outcome[1]}") from _WorkerTraceback(
                self._outcome[2]
            )
        return self._outcome[1], self._outcome[2]

    def close(self) -> None:
        """Stop the worker if it still runs (an error or Ctrl-C here) and reap it (its CPU time
        then counts among this process's children's)."""
        if self._outcome is not None:  # it has said all it will: let it end by itself
            self.process.join(5)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(5)
            if self.process.is_alive():
                self.process.kill()
        self.process.join()
        self._conn.close()

    def _receive(self, step: Callable[[str], None]) -> None:
        try:
            message = self._conn.recv()
        except (EOFError, OSError):
            self._died()
        if message[0] == "step":
            step(message[1])
        else:
            self._outcome = message

    def _died(self) -> NoReturn:
        self.process.join()
        code = self.process.exitcode
        if code is not None and code < 0:
            try:
                how = f"was killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"was killed by signal {-code}"
        else:
            how = f"exited with status {code}"
        raise TralignError(
            f"the figure worker process (pid {self.process.pid}) {how} before it finished the figures; "
            "--jobs 1 draws them in this process"
        )
