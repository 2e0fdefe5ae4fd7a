"""A run's report: one self-contained HTML page plus Markdown and LaTeX versions of its tables.

``build_report(run_dir, out_dir)`` writes

* ``index.html``: first what the run shows (a paragraph per data set: the method with the fewest
  failures, ties stated as ties, what the paired tests can and cannot tell apart), then the
  tables (sortable by clicking a header), every figure embedded as a PNG data URI (so the file
  can be mailed or archived alone) and the metadata (command lines, versions, git commit,
  data-set checksums); see :mod:`tralign.reporting.page`;
* ``tables.md`` and ``tables.tex``: the same tables for a README or a paper;
* ``figures/*.png`` and ``figures/*.svg`` (:mod:`tralign.reporting.views`).

The tables come from :mod:`tralign.reporting.stats_tables` and render through the one table
model of :mod:`tralign.reporting.tables`, which escapes every string from the user or the data
(method specs, tags, paths, reasons) for its target. Errors are absolute errors of shifts
``x_live - x_map`` in px; no-estimate pairs are failures. Methods are ranked by the
coverage-aware rule of :func:`tralign.evaluation.metrics.rank_methods`.

With more than one core free to use (``jobs``), the figures of each data set are drawn in a
forked worker process (:mod:`tralign.reporting.worker`) while this one computes the tables;
the files are the same either way.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from tralign.errors import ConfigError
from tralign.evaluation import stats
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, rank_methods, summarize
from tralign.evaluation.store import RunStore, require_results
from tralign.reporting import views
from tralign.reporting.conclusion import conclusion
from tralign.reporting.page import ReportContent, page_tables, prepare_html, render_html, render_latex, render_markdown
from tralign.reporting.stats_tables import distribution_tables, kpi_tables, paired_tables, summary_tables, thesis_tables
from tralign.reporting.tables import Table
from tralign.reporting.views import FigureItem, dataset_figures
from tralign.reporting.worker import FigureWorker, report_jobs

#: called as ``progress(done, total, what)`` while a report is built
Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class TableOptions:
    """What the report's statistics are computed with: see :func:`build_report`."""

    baselines: Sequence[str] = ()
    methods: Sequence[str] = ()
    alternative: str = "method-smaller"
    select: str = "rank"
    threshold: float = DEFAULT_THRESHOLD
    by: Sequence[str] = ("condition", "sequence", "position", "tag")
    alpha: float = 0.05
    n_resamples: int = 999
    seed: int = 0
    cluster: str | None = "auto"


def build_report(
    run_dir: str | Path,
    out_dir: str | Path | None = None,
    baselines: Sequence[str] = (),
    methods: Sequence[str] = (),
    alternative: str = "method-smaller",
    select: str = "rank",
    threshold: float = DEFAULT_THRESHOLD,
    by: Sequence[str] = ("condition", "sequence", "position", "tag"),
    match_views: bool = True,
    figures_too: bool = True,
    alpha: float = 0.05,
    n_resamples: int = 999,
    seed: int = 0,
    cluster: str | None = "auto",
    progress: Progress | None = None,
    jobs: int | None = None,
) -> Path:
    """Write the report of ``run_dir`` into ``out_dir`` (default ``run_dir/report``); return index.html's path.

    Paired tests: with ``baselines``, the best of them by ``select`` (default: the coverage-aware
    rank) against each of ``methods`` (all other methods when not given); one baseline names
    the report's reference outright. Without, the best-ranked method of each data set against
    every other method, testing whether the others have larger errors. Bootstrap intervals
    (``n_resamples``, ``seed``, resampling ``cluster``) are computed once per table row.
    ``figures_too=False`` writes the tables only (figures are most of a report's cost).

    ``jobs``: processes that build the report (see :func:`~tralign.reporting.worker.report_jobs`;
    default: 2 where more than one core is free to use). With 2 or more, a forked worker draws
    the data sets' figures while this process computes the tables (more than 2 are not used);
    1 draws everything here. The files are the same either way.
    """
    options = TableOptions(baselines, methods, alternative, select, threshold, by, alpha, n_resamples, seed, cluster)
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "report"
    jobs = report_jobs(jobs)
    results = require_results(run_dir)
    meta = RunStore(run_dir).read_meta()
    views.reset_pair_cache()  # once per report: the data set may have changed since the last one
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    all_methods = list(results["method"].unique())
    datasets = list(results["dataset"].unique())
    has_curves = [m for m in all_methods if (meta.get("methods", {}).get(m) or {}).get("class") != "FeatureAligner"]
    views_too = match_views and figures_too
    total = 4 + (5 * len(datasets) if figures_too else 0) + (len(datasets) * (1 + len(has_curves)) if views_too else 0)
    step = _Steps(total, progress)
    from tralign.reporting.robustness_report import Resampling

    resampling = Resampling(n_resamples, seed, cluster)
    worker = FigureWorker.start(results, datasets, fig_dir, threshold, resampling) if figures_too and jobs > 1 else None

    def own_step(what: str) -> None:
        if worker is not None:  # the worker's progress first: it is older than this step
            worker.poll(step)
        step(what)

    try:
        sections, paragraphs = report_tables(results, options, all_methods, own_step)
        # rendered now, while the worker may still be drawing: no table needs a figure
        tables_only = ReportContent(run_dir, meta, sections, [], [], paragraphs)
        html_tables, markdown, latex = page_tables(sections), render_markdown(tables_only), render_latex(tables_only)
        figs: list[tuple[str, list[FigureItem]]] = []
        notes: list[str] = []
        if figures_too and worker is None:
            figs, notes = dataset_figures(results, datasets, fig_dir, threshold, step, resampling)
        view_figs, view_notes = (
            views.match_views(results, meta, datasets, all_methods, has_curves, select, threshold, fig_dir, own_step)
            if views_too
            else ([], [])
        )
        if worker is not None:  # the page embeds the figures: they must all be there
            prepare_html()  # the template's import and compilation, while the worker draws
            figs, notes = worker.result(step)
        content = ReportContent(run_dir, meta, sections, figs + view_figs, notes + view_notes, paragraphs)
        (out / "index.html").write_text(render_html(content, out, html_tables), encoding="utf-8")
        (out / "tables.md").write_text(markdown, encoding="utf-8")
        (out / "tables.tex").write_text(latex, encoding="utf-8")
        _forget_stale_figures(fig_dir, [item for _, items in figs + view_figs for item in items])
    finally:
        if worker is not None:  # reaped after the page is written: its exit is no one's wait
            worker.close()
    step("page written")
    return out / "index.html"


#: the figure files the last report wrote into its figures/ folder (one name a line)
FIGURES_LIST = ".tralign-figures"


def _forget_stale_figures(fig_dir: Path, items: Sequence[FigureItem]) -> None:
    """Delete the figure files an earlier report wrote into ``fig_dir`` that this one did not
    (a method or data set gone from the run, a figure not drawn this time, ``--no-figures``),
    so that figures/ shows this report only; files the report never wrote are the user's and
    stay. The names written now are kept in :data:`FIGURES_LIST` for the next report."""
    written = sorted({f"{item.stem}.{fmt}" for item in items for fmt in ("png", "svg")})
    listing = fig_dir / FIGURES_LIST
    try:
        earlier = listing.read_text(encoding="utf-8").splitlines()
    except (FileNotFoundError, UnicodeDecodeError):
        earlier = []
    for name in set(earlier) - set(written):
        path = fig_dir / name
        # only plain names of this folder: the list is a file anyone could have edited
        if name and Path(name).name == name and name not in (".", "..") and path.is_file() and not path.is_symlink():
            path.unlink()
    listing.write_text("".join(f"{name}\n" for name in written), encoding="utf-8")


class _Steps:
    """Counts the report's steps and passes each to ``progress``."""

    def __init__(self, total: int, progress: Progress | None):
        self.total, self.done, self.progress = total, 0, progress

    def __call__(self, what: str) -> None:
        self.done += 1
        if self.progress is not None:
            self.progress(self.done, self.total, what)


def report_tables(
    results: pd.DataFrame, options: TableOptions, all_methods: list[Any], step: Callable[[str], None]
) -> tuple[list[tuple[str, list[Table]]], list[str]]:
    """The report's sections of tables in page order (empty sections left out), and what the run
    shows (:func:`~tralign.reporting.conclusion.conclusion`, from the same summary and tests)."""
    o = options
    overall = summarize(results, threshold=o.threshold, ci=True, cluster=o.cluster, n_resamples=o.n_resamples, seed=o.seed)
    sections: list[tuple[str, list[Table]]] = [
        (
            "Summary",
            summary_tables(
                results, None, o.threshold, ci=True, n_resamples=o.n_resamples, seed=o.seed, cluster=o.cluster, summary=overall
            ),
        )
    ]
    sections.append(("Thesis layout by condition", thesis_tables(results, "condition", o.threshold)))
    step("summary tables")
    breakdowns: list[Table] = []
    for key in o.by:
        breakdowns += summary_tables(results, key, o.threshold)
    sections.append(("Breakdowns", breakdowns))
    sections.append(("Distribution shape", distribution_tables(results, "condition")))
    step("breakdowns")
    rows, alt, how = paired_rows(results, o, all_methods)
    if rows:
        sections.append(("Paired tests", paired_tables(rows, alt, how, o.alpha)))
    sections.append(("Consecutive failures", kpi_tables(results, o.threshold)))
    from tralign.reporting.robustness_report import robustness_section

    sections += robustness_section(results, o.threshold, o.n_resamples, o.seed, o.cluster)
    step("paired tests")
    return [(t, tabs) for t, tabs in sections if tabs], conclusion(rank_methods(overall), rows, o.threshold)


def paired_rows(results: pd.DataFrame, o: TableOptions, all_methods: list[Any]) -> tuple[list[stats.PairedResult], str, str]:
    """The paired tests of the report, their alternative and how the baseline was chosen (in words)."""
    options: dict[str, Any] = dict(
        alpha=o.alpha, cluster=o.cluster, n_resamples=o.n_resamples, seed=o.seed, threshold=o.threshold
    )
    if o.baselines:
        proposed = list(o.methods) or [m for m in all_methods if m not in o.baselines]
        rows = stats.compare_methods(
            results, list(o.baselines), proposed, by="condition", alternative=o.alternative, select=o.select, **options
        )
        reference = "the named baseline" if len(o.baselines) == 1 else f"best of {', '.join(o.baselines)} by {o.select}"
        return rows, o.alternative, f"{reference} vs {', '.join(proposed)}"
    # --method without --baseline narrows the methods tested against the best one (it was ignored)
    wanted = list(o.methods)
    missing = [m for m in wanted if m not in all_methods]
    if missing:
        known = ", ".join(sorted(map(str, all_methods)))
        raise ConfigError(f"method(s) not in this run: {', '.join(missing)}; the run has: {known}")
    rows = []
    for _, frame in results.groupby("dataset", sort=False):
        ms = list(frame["method"].unique())
        tested = [m for m in ms if m in wanted] if wanted else ms
        if len(ms) >= 2 and tested:
            rows += stats.compare_methods(frame, ms, tested, by=None, alternative="method-larger", select=o.select, **options)
    others = ", ".join(wanted) if wanted else "each other method"
    return rows, "method-larger", f"best method by {o.select} (baseline) vs {others}"
