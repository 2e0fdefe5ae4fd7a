"""A report's figures: the per-data-set plots, match views and similarity curves.

:func:`dataset_figures` draws the plots of each data set from the results alone (the report's
:mod:`~tralign.reporting.worker` may run it in a forked process); :func:`match_views` re-runs
methods on a few pairs to draw their matches and similarity curves, which needs the images, so
it reopens each data set as ``meta.json`` describes it (a manifest run by its manifest file).
Errors are absolute errors of shifts ``x_live - x_map`` in px.
"""

from __future__ import annotations

import functools
import hashlib
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from tralign.errors import TralignError
from tralign.evaluation import stats
from tralign.reporting.tables import fmt_px

if TYPE_CHECKING:
    from tralign.reporting.robustness_report import Resampling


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


def reset_pair_cache() -> None:
    """Forget the data sets opened so far (a report opens each once; the next may find them changed)."""
    _pairs_of.cache_clear()


def dataset_source(name: str, info: dict[str, Any]) -> str:
    """The path data set ``name`` was opened from, by its ``meta.json`` record: ``source`` (the
    manifest file or the folder given). Runs written before ``source`` was recorded keep only
    ``root``, which for a manifest is its folder: the manifest is then the file there named as
    the data set (a manifest's default name is its file's stem)."""
    if info.get("source"):
        return str(info["source"])
    root = Path(str(info["root"]))
    if info.get("loader") == "manifest" and root.is_dir():
        for suffix in (".csv", ".yaml", ".yml"):
            if (root / f"{name}{suffix}").is_file():
                return str(root / f"{name}{suffix}")
    return str(root)


def _find_pair(meta: dict[str, Any], dataset: str, pair_id: str) -> Any:
    info = meta.get("datasets", {}).get(dataset)
    if not info:
        raise TralignError(f"data set {dataset!r} is not described in the run's meta.json")
    source = dataset_source(dataset, info)
    pairs = _pairs_of(source, info.get("loader"), json.dumps(info.get("options") or {}, sort_keys=True))
    if pair_id not in pairs:
        raise TralignError(f"pair {pair_id!r} not found in {source}")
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
    from tralign.reporting import figures, view_figures  # matplotlib is slow to import: only when drawing

    fig = view_figures.match_view_figure(map_img, live_img, map_prep.xy, live_prep.xy, est, gt=pair.gt_shift, title=title)
    figures.save(fig, stem)
    stored = row.get("estimate")
    caption = f"Stored estimate {fmt_px(stored)} px, gt {fmt_px(pair.gt_shift)} px{changed}."
    return FigureItem(title, stem.name, caption)


def _peaks_transforms() -> tuple[Callable[[np.ndarray, np.ndarray], dict[str, tuple[np.ndarray, np.ndarray]]] | None, str]:
    """The thesis's curve transforms (spline, Gaussian, top-hat, top-hat + Gaussian) from
    ``tralign.methods.peaks``; without that module only the raw curve is drawn, and the note says so."""
    try:
        from tralign.methods.peaks import PEAK_TRANSFORMS, transform_curve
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
    from tralign.reporting import figures, view_figures

    fig = view_figures.similarity_curve_figure(shifts, sim, extra, gt=pair.gt_shift, estimate=est.shift, title=title, note=note)
    figures.save(fig, stem)
    return FigureItem(title, stem.name, note)


def pick_pairs(results: pd.DataFrame, method: str, dataset: str) -> list[pd.Series]:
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
    results: pd.DataFrame,
    datasets: Sequence[Any],
    fig_dir: Path,
    threshold: float,
    step: Callable[[str], None],
    resampling: Resampling | None = None,
) -> tuple[list[tuple[str, list[FigureItem]]], list[str]]:
    """Draw and save the figures of each data set; return them by data set, and notes on those not drawn.
    ``resampling``: the bootstrap of the report's intervals, for the figures that draw them (None: 999, seed 0, auto)."""
    from tralign.reporting import confidence_figures, figures  # matplotlib is slow to import: a tables-only report skips it

    figs: list[tuple[str, list[FigureItem]]] = []
    notes: list[str] = []
    for dataset in datasets:
        items = []
        prefix = slug(str(dataset))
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
            stem = fig_dir / f"{prefix}-{name}"
            kwargs: dict[str, Any] = {"threshold": threshold} if name != "box" else {}
            try:
                figures.save(make(results, dataset, **kwargs), stem)
            except Exception as err:  # one odd figure must not cost the whole report
                notes.append(f"{dataset}: {name} figure not drawn ({type(err).__name__}: {err})")
                continue
            items.append(FigureItem(f"{dataset}: {name}", stem.name, caption))
        items += _robustness_figures(results, str(dataset), fig_dir, prefix, threshold, notes, resampling)
        figs.append((str(dataset), items))
    return figs, notes


def _robustness_figures(
    results: pd.DataFrame,
    dataset: str,
    fig_dir: Path,
    prefix: str,
    threshold: float,
    notes: list[str],
    resampling: Resampling | None = None,
) -> list[FigureItem]:
    """The robustness curves and per-method summaries of a run with clean and synthetic pairs."""
    from tralign.reporting.robustness_report import DEFAULT_RESAMPLING, robustness_figure_files

    try:
        files = robustness_figure_files(results, dataset, fig_dir, prefix, threshold, resampling or DEFAULT_RESAMPLING)
        return [FigureItem(*item) for item in files]
    except Exception as err:  # one odd figure must not cost the whole report
        notes.append(f"{dataset}: robustness figures not drawn ({type(err).__name__}: {err})")
        return []


def match_views(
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
        for k, row in enumerate(pick_pairs(results, method, str(dataset))):
            item = match_view(meta, row, fig_dir / f"{slug(str(dataset))}-match-{k}")
            if isinstance(item, str):
                notes.append(item)
            else:
                views.append(item)
    curves: list[FigureItem] = []
    for method in has_curves:
        for dataset in datasets:
            step(f"{dataset}: similarity curve of {method}")
            picks = pick_pairs(results, method, str(dataset))
            if picks:
                item = similarity_view(meta, picks[0], fig_dir / f"{slug(str(dataset))}-m{all_methods.index(method)}-curve")
                if isinstance(item, FigureItem):
                    curves.append(item)
                elif item:
                    notes.append(item)
    return [
        ("Match views (best-ranked feature matcher per data set: a typical pair and its worst one)", views),
        ("Similarity curves", curves),
    ], notes


_DIGEST_END = re.compile(r"-[0-9a-f]{10}$")  # what slug appends: a name that ends so gets its own digest too


def slug(text: str) -> str:
    """A file-name-safe form of ``text`` that no other text shares: where characters had to be
    replaced or the name cut (``set<1>`` and ``set_1_`` would both be ``set_1_``), a digest of
    the original follows, so two data sets never draw into the same figure files."""
    safe = "".join(ch if ch.isascii() and (ch.isalnum() or ch in "-_") else "_" for ch in text)
    if safe == text and 0 < len(text) <= 60 and not _DIGEST_END.search(text):
        return text
    return f"{safe[:60]}-{hashlib.sha256(text.encode()).hexdigest()[:10]}"
