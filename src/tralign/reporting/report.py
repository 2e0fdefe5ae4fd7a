"""A run's report: one self-contained HTML page plus Markdown and LaTeX versions of its tables.

``build_report(run_dir, out_dir)`` writes

* ``index.html``: metadata (command lines, versions, git commit, data-set checksums), the
  tables (sortable by clicking a header) and every figure embedded as a PNG data URI, so
  the file can be mailed or archived alone; the page is the Jinja2 template
  ``templates/report.html.j2`` (autoescaped);
* ``tables.md`` and ``tables.tex``: the same tables for a README or a paper;
* ``figures/*.png`` and ``figures/*.svg``.

The tables come from :mod:`tralign.reporting.stats_tables` and render through the one table
model of :mod:`tralign.reporting.tables`, which escapes every string from the user or the data
(method specs, tags, paths, reasons) for its target. Errors are absolute errors of shifts
``x_live - x_map`` in px; no-estimate pairs are failures. Methods are ranked by the
coverage-aware rule of :func:`tralign.evaluation.metrics.rank_methods`.

With more than one core free to use (``jobs``), the figures of each data set are drawn in a
forked worker process while this one computes the tables; the files are the same either way.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import json
import os
import re
import signal
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import pandas as pd

from tralign.errors import ConfigError, TralignError
from tralign.evaluation import stats
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, RANKING_RULE
from tralign.evaluation.runner import load_results
from tralign.evaluation.store import RunStore
from tralign.reporting.stats_tables import (
    distribution_tables,
    kpi_tables,
    paired_tables,
    summary_tables,
    thesis_tables,
)
from tralign.reporting.tables import (  # noqa: F401  (re-exported for callers of the old module)
    Formatter,
    Table,
    fmt_2,
    fmt_int,
    fmt_p,
    fmt_pct,
    fmt_px,
    fmt_text,
    fmt_w,
    latex_escape,
    markdown_escape,
    table_html,
    table_latex,
    table_markdown,
)

#: called as ``progress(done, total, what)`` while a report is built
Progress = Callable[[int, int, str], None]


# --- figures -----------------------------------------------------------------------------


@dataclass
class FigureItem:
    title: str
    stem: str
    caption: str = ""


@functools.lru_cache(maxsize=8)
def _pairs_of(root: str, loader: str | None, options: str) -> dict[str, Any]:
    """The pairs of a data set by id; opened once per report, not once per figure."""
    from tralign.datasets import open_dataset

    ds = open_dataset(root, loader=loader, **json.loads(options))
    return {pair.id: pair for pair in ds.pairs}


def _find_pair(meta: dict[str, Any], dataset: str, pair_id: str) -> Any:
    info = meta.get("datasets", {}).get(dataset)
    if not info:
        raise TralignError(f"data set {dataset!r} is not described in the run's meta.json")
    pairs = _pairs_of(str(info["root"]), info.get("loader"), json.dumps(info.get("options") or {}, sort_keys=True))
    if pair_id not in pairs:
        raise TralignError(f"pair {pair_id!r} not found in {info['root']}")
    return pairs[pair_id]


def match_view(meta: dict[str, Any], row: pd.Series, stem: Path) -> FigureItem | str:
    """Re-run the row's method on its pair and draw the matches; a string says why not."""
    import tralign

    try:
        pair = _find_pair(meta, str(row["dataset"]), str(row["pair_id"]))
        aligner = tralign.get_method(str(row["method"]))
        map_img, live_img = pair.load(color=aligner.color)
        map_prep, live_prep = aligner.prepare(map_img), aligner.prepare(live_img)
        est = aligner.compare(map_prep, live_prep)
    except Exception as err:  # a report must not die because one image moved
        return f"match view of {row['method']} on {row['dataset']} {row['pair_id']} not drawn: {err}"
    if "match_idx" not in est.info or not hasattr(map_prep, "xy"):
        return f"{row['method']} is not a feature matcher: no match view"
    changed = ""
    stored_cfg = meta.get("methods", {}).get(str(row["method"]))
    if stored_cfg is not None and json.loads(json.dumps(aligner.config(), default=str)) != stored_cfg:
        changed = " (the method's configuration changed since the run: re-computed with the current one)"
    title = f"{row['method']} on {row['dataset']} {row['pair_id']}"
    from tralign.reporting import figures  # matplotlib is slow to import: only when drawing

    fig = figures.match_view_figure(map_img, live_img, map_prep.xy, live_prep.xy, est, gt=pair.gt_shift, title=title)
    figures.save(fig, stem)
    stored = row.get("estimate")
    caption = f"Stored estimate {fmt_px(stored)} px, gt {fmt_px(pair.gt_shift)} px{changed}."
    return FigureItem(title, stem.name, caption)


def _peaks_transforms() -> tuple[Callable[[np.ndarray, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]] | None, str]:
    """The thesis's curve transforms (spline, Gaussian, top-hat, top-hat + Gaussian) from
    ``tralign.nn.peaks``; without that module only the raw curve is drawn, and the note says so."""
    try:
        from tralign.nn.peaks import PEAK_TRANSFORMS, transform_curve
    except ImportError as err:
        return None, f"curve transforms unavailable ({err}): only the raw curve is drawn"

    def run(shifts: np.ndarray, sim: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        return {name: transform_curve(shifts, sim, name) for name in PEAK_TRANSFORMS if name != "none"}

    return run, ""


def similarity_view(meta: dict[str, Any], row: pd.Series, stem: Path) -> FigureItem | str:
    import tralign

    try:
        pair = _find_pair(meta, str(row["dataset"]), str(row["pair_id"]))
        aligner = tralign.get_method(str(row["method"]))
        map_img, live_img = pair.load(color=aligner.color)
        est = aligner.align(map_img, live_img)
    except Exception as err:
        return f"similarity curve of {row['method']} on {row['pair_id']} not drawn: {err}"
    if est.curve is None:
        return ""
    transform, note = _peaks_transforms()
    shifts, sim = est.curve
    extra = transform(shifts, sim) if transform else {}
    title = f"{row['method']} on {row['dataset']} {row['pair_id']}"
    from tralign.reporting import figures

    fig = figures.similarity_curve_figure(shifts, sim, extra, gt=pair.gt_shift, estimate=est.shift, title=title, note=note)
    figures.save(fig, stem)
    return FigureItem(title, stem.name, note)


def _pick_pairs(results: pd.DataFrame, method: str, dataset: str) -> list[pd.Series]:
    """A typical success (median error among successes) and the worst failure with an estimate."""
    frame = stats.scored(results[(results["dataset"] == dataset) & (results["method"] == method)])
    ok = frame[frame["status"] == "ok"].sort_values("abs_error")
    if ok.empty:
        return []
    picks = [ok.iloc[len(ok) // 2]]
    if len(ok) > 1 and ok.iloc[-1]["pair_id"] != picks[0]["pair_id"]:
        picks.append(ok.iloc[-1])
    return picks


def dataset_figures(
    results: pd.DataFrame, datasets: Sequence[Any], fig_dir: Path, threshold: float, step: Callable[[str], None]
) -> tuple[list[tuple[str, list[FigureItem]]], list[str]]:
    """Draw and save the figures of each data set; return them by data set, and notes on those not drawn."""
    from tralign.reporting import confidence_figures, figures  # matplotlib is slow to import: a tables-only report skips it

    figs: list[tuple[str, list[FigureItem]]] = []
    notes: list[str] = []
    for dataset in datasets:
        items = []
        slug = _slug(str(dataset))
        for name, make, caption in (
            ("threshold", figures.threshold_curve_figure, "Failure rate vs error threshold; failures include no-estimate pairs."),
            ("cdf", figures.error_cdf_figure, "Share of pairs with |error| ≤ x; curves end at the method's coverage."),
            ("box", figures.condition_box_figure, "|error| per condition, pairs with an estimate."),
            ("positions", figures.position_figure, "Which places are hard: failure rate per position."),
            (
                "risk-coverage",
                confidence_figures.risk_coverage_figure,
                "Failure rate among the pairs kept when the least "
                "confident are dropped (no estimate = failure and least confident); AURC in the legend.",
            ),
        ):
            step(f"{dataset}: {name} figure")
            subset = results[results["dataset"] == dataset]
            if name == "positions" and pd.to_numeric(subset["position"], errors="coerce").isna().all():
                continue  # the data set does not say where along the path its pairs are
            if name == "risk-coverage" and (
                "confidence" not in subset or pd.to_numeric(subset["confidence"], errors="coerce").isna().all()
            ):
                continue  # no method of this run reports a confidence
            stem = fig_dir / f"{slug}-{name}"
            kwargs = {"threshold": threshold} if name != "box" else {}
            try:
                figures.save(make(results, dataset, **kwargs), stem)
            except Exception as err:  # one odd figure must not cost the whole report
                notes.append(f"{dataset}: {name} figure not drawn ({type(err).__name__}: {err})")
                continue
            items.append(FigureItem(f"{dataset}: {name}", stem.name, caption))
        figs.append((str(dataset), items))
    return figs, notes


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


def _draw_in_worker(
    conn: Any, parent_pid: int, results: pd.DataFrame, datasets: list[Any], fig_dir: Path, threshold: float
) -> None:
    from tralign.evaluation.executors import init_worker

    try:
        init_worker(1, parent_pid)
        figs, notes = dataset_figures(results, datasets, fig_dir, threshold, lambda what: conn.send(("step", what)))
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
    def start(cls, results: pd.DataFrame, datasets: list[Any], fig_dir: Path, threshold: float) -> FigureWorker | None:
        """The running worker, or None where it cannot fork (the caller then draws the figures itself)."""
        import multiprocessing

        from tralign.evaluation.executors import start_method

        if start_method(1) != "fork":
            return None
        context = multiprocessing.get_context("fork")
        receiver, sender = context.Pipe(duplex=False)
        process = context.Process(
            target=_draw_in_worker,
            args=(sender, os.getpid(), results, datasets, fig_dir, threshold),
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


# --- the page ----------------------------------------------------------------------------


@dataclass
class ReportContent:
    run_dir: Path
    meta: dict[str, Any]
    sections: list[tuple[str, list[Table]]]
    figures: list[tuple[str, list[FigureItem]]]
    notes: list[str]


@functools.lru_cache(maxsize=1)
def _template() -> Any:
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("tralign.reporting", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    return env.get_template("report.html.j2")


def page_tables(sections: list[tuple[str, list[Table]]]) -> list[dict[str, Any]]:
    """The page's sections of tables, each table as HTML (:func:`table_html` escapes it)."""
    return [{"title": t, "tables": [table_html(x) for x in tabs]} for t, tabs in sections]


def render_html(content: ReportContent, out_dir: Path, tables: list[dict[str, Any]] | None = None) -> str:
    """The page from ``templates/report.html.j2``; Jinja2 autoescapes every value, the tables
    arrive escaped by :func:`table_html` (or as :func:`page_tables` of the content's sections)."""
    meta = content.meta
    datasets = [
        {
            "name": name,
            "root": info.get("root", ""),
            "loader": info.get("loader", ""),
            "options": json.dumps(info.get("options", {})),
            "pairs": info.get("pairs", ""),
            "sha256": info.get("sha256", ""),
            "problems": "; ".join(map(str, info.get("problems") or [])) or "none",
        }
        for name, info in meta.get("datasets", {}).items()
    ]
    invocations = [
        {
            "command": i.get("command", ""),
            "started": i.get("started", ""),
            "git_commit": i.get("git_commit"),
            "threads": i.get("threads", ""),
            "host": i.get("host", ""),
            "versions": ", ".join(f"{k} {v}" for k, v in (i.get("versions") or {}).items()),
        }
        for i in meta.get("invocations", [])
    ]
    figs = [
        {
            "title": title,
            "figs": [
                {
                    "title": it.title,
                    "stem": it.stem,
                    "caption": it.caption,
                    "data": base64.b64encode((out_dir / "figures" / f"{it.stem}.png").read_bytes()).decode("ascii"),
                }
                for it in items
            ],
        }
        for title, items in content.figures
    ]
    return _template().render(
        run_name=content.run_dir.name,
        run_dir=str(content.run_dir),
        meta={"created": meta.get("created", "?")},
        generated=datetime.now(UTC).isoformat(timespec="seconds"),
        ranking=f"Ranking: {RANKING_RULE}.",
        notes=content.notes,
        sections=tables if tables is not None else page_tables(content.sections),
        figures=figs,
        datasets=datasets,
        invocations=invocations,
        methods=json.dumps(meta.get("methods", {}), indent=1) if meta.get("methods") else "",
    )


def render_markdown(content: ReportContent) -> str:
    lines = [f"# tralign report: {markdown_escape(content.run_dir.name)}", "", f"Ranking: {markdown_escape(RANKING_RULE)}.", ""]
    for title, tables in content.sections:
        lines += [f"## {markdown_escape(title)}", ""]
        lines += [table_markdown(t) for t in tables]
    return "\n".join(lines)


def render_latex(content: ReportContent) -> str:
    lines = [f"% tralign report tables for {latex_escape(content.run_dir.name)}; \\input{{}} into a document", ""]
    for title, tables in content.sections:
        lines += [f"% --- {title}", *[table_latex(t) for t in tables]]
    return "\n".join(lines)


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

    ``jobs``: processes that build the report (see :func:`report_jobs`; default: 2 where more
    than one core is free to use). With 2 or more, a forked worker draws the data sets' figures
    while this process computes the tables (more than 2 are not used); 1 draws everything here.
    The files are the same either way.
    """
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir / "report"
    jobs = report_jobs(jobs)
    results = load_results(run_dir)
    if results.empty:
        raise TralignError(f"{run_dir}: the run has no results yet")
    meta = RunStore(run_dir).read_meta()
    _pairs_of.cache_clear()  # once per report: the data set may have changed since the last one
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    all_methods = list(results["method"].unique())
    datasets = list(results["dataset"].unique())
    has_curves = [m for m in all_methods if (meta.get("methods", {}).get(m) or {}).get("class") != "FeatureAligner"]
    match_views = match_views and figures_too
    total = 4 + (5 * len(datasets) if figures_too else 0) + (len(datasets) * (1 + len(has_curves)) if match_views else 0)
    done = 0

    def step(what: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total, what)

    worker = FigureWorker.start(results, datasets, fig_dir, threshold) if figures_too and jobs > 1 else None

    def own_step(what: str) -> None:
        if worker is not None:  # the worker's progress first: it is older than this step
            worker.poll(step)
        step(what)

    try:
        sections = _report_tables(
            results,
            baselines,
            methods,
            alternative,
            select,
            threshold,
            by,
            alpha,
            n_resamples,
            seed,
            cluster,
            all_methods,
            own_step,
        )
        # rendered now, while the worker may still be drawing: no table needs a figure
        tables_only = ReportContent(run_dir, meta, sections, [], [])
        html_tables, markdown, latex = page_tables(sections), render_markdown(tables_only), render_latex(tables_only)
        figs: list[tuple[str, list[FigureItem]]] = []
        notes: list[str] = []
        if figures_too and worker is None:
            figs, notes = dataset_figures(results, datasets, fig_dir, threshold, step)
        view_figs, view_notes = (
            _match_views(results, meta, datasets, all_methods, has_curves, select, threshold, fig_dir, own_step)
            if match_views
            else ([], [])
        )
        if worker is not None:  # the page embeds the figures: they must all be there
            figs, notes = worker.result(step)
        content = ReportContent(run_dir, meta, sections, figs + view_figs, notes + view_notes)
        (out / "index.html").write_text(render_html(content, out, html_tables), encoding="utf-8")
        (out / "tables.md").write_text(markdown, encoding="utf-8")
        (out / "tables.tex").write_text(latex, encoding="utf-8")
    finally:
        if worker is not None:  # reaped after the page is written: its exit is no one's wait
            worker.close()
    step("page written")
    return out / "index.html"


def _report_tables(
    results: pd.DataFrame,
    baselines: Sequence[str],
    methods: Sequence[str],
    alternative: str,
    select: str,
    threshold: float,
    by: Sequence[str],
    alpha: float,
    n_resamples: int,
    seed: int,
    cluster: str | None,
    all_methods: list[Any],
    step: Callable[[str], None],
) -> list[tuple[str, list[Table]]]:
    """The report's sections of tables, in page order (empty sections left out)."""
    sections: list[tuple[str, list[Table]]] = [
        ("Summary", summary_tables(results, None, threshold, ci=True, n_resamples=n_resamples, seed=seed, cluster=cluster))
    ]
    sections.append(("Thesis layout by condition", thesis_tables(results, "condition", threshold)))
    step("summary tables")
    breakdowns: list[Table] = []
    for key in by:
        breakdowns += summary_tables(results, key, threshold)
    sections.append(("Breakdowns", breakdowns))
    sections.append(("Distribution shape", distribution_tables(results, "condition")))
    step("breakdowns")

    options = dict(alpha=alpha, cluster=cluster, n_resamples=n_resamples, seed=seed, threshold=threshold)
    if baselines:
        proposed = list(methods) or [m for m in all_methods if m not in baselines]
        rows = stats.compare_methods(
            results, list(baselines), proposed, by="condition", alternative=alternative, select=select, **options
        )
        reference = "the named baseline" if len(baselines) == 1 else f"best of {', '.join(baselines)} by {select}"
        how = f"{reference} vs {', '.join(proposed)}"
        alt = alternative
    else:
        alt = "method-larger"
        rows = []
        for dataset, frame in results.groupby("dataset", sort=False):
            ms = list(frame["method"].unique())
            if len(ms) < 2:
                continue
            rows += stats.compare_methods(frame, ms, ms, by=None, alternative=alt, select=select, **options)
        how = f"best method by {select} (baseline) vs each other method"
    if rows:
        sections.append(("Paired tests", paired_tables(rows, alt, how, alpha)))
    sections.append(("Consecutive failures", kpi_tables(results, threshold)))
    step("paired tests")
    return [(t, tabs) for t, tabs in sections if tabs]


def _match_views(
    results: pd.DataFrame,
    meta: dict[str, Any],
    datasets: list[Any],
    all_methods: list[Any],
    has_curves: list[Any],
    select: str,
    threshold: float,
    fig_dir: Path,
    step: Callable[[str], None],
) -> tuple[list[tuple[str, list[FigureItem]]], list[str]]:
    """Match views and similarity curves (methods re-run on their images), and notes on those not drawn."""
    notes: list[str] = []
    views: list[FigureItem] = []
    # the match view needs matches: the best-ranked feature matcher, which need not be the best method
    matchers = [m for m in all_methods if "Feature" in str((meta.get("methods", {}).get(m) or {}).get("class", "Feature"))]
    best = stats.select_best(results, matchers, select, threshold) if matchers else {}
    for dataset in datasets:
        step(f"{dataset}: match views")
        method = best.get(str(dataset))
        if method is None:
            continue
        for k, row in enumerate(_pick_pairs(results, method, str(dataset))):
            item = match_view(meta, row, fig_dir / f"{_slug(str(dataset))}-match-{k}")
            if isinstance(item, str):
                notes.append(item)
            else:
                views.append(item)
    curves: list[FigureItem] = []
    for method in has_curves:
        for dataset in datasets:
            step(f"{dataset}: similarity curve of {method}")
            picks = _pick_pairs(results, method, str(dataset))
            if picks:
                item = similarity_view(meta, picks[0], fig_dir / f"{_slug(str(dataset))}-m{all_methods.index(method)}-curve")
                if isinstance(item, FigureItem):
                    curves.append(item)
                elif item:
                    notes.append(item)
    return [
        ("Match views (best-ranked feature matcher per data set: a typical pair and its worst one)", views),
        ("Similarity curves", curves),
    ], notes


_DIGEST_END = re.compile(r"-[0-9a-f]{10}$")  # what _slug appends: a name that ends so gets its own digest too


def _slug(text: str) -> str:
    """A file-name-safe form of ``text`` that no other text shares: where characters had to be
    replaced or the name cut (``set<1>`` and ``set_1_`` would both be ``set_1_``), a digest of
    the original follows, so two data sets never draw into the same figure files."""
    safe = "".join(ch if ch.isascii() and (ch.isalnum() or ch in "-_") else "_" for ch in text)
    if safe == text and 0 < len(text) <= 60 and not _DIGEST_END.search(text):
        return text
    return f"{safe[:60]}-{hashlib.sha256(text.encode()).hexdigest()[:10]}"
