"""The robustness ratio and the summary of a robustness run (:mod:`tralign.evaluation.robustness`).

**Robustness ratio** of a method on a data set: the mean failure rate over the grid's cells
(every synthetic condition x severity, clean excluded, each cell weighing the same) divided by
its clean failure rate, ``R = mean_k(f_k / n_k) / (f_c / n_c)``. With no clean failure
(``f_c = 0``) that ratio is undefined; it is then reported with one pseudo-failure added to the
clean pairs and to every cell, ``R = mean_k((f_k + 1) / n_k) / (1 / n_c)``, and marked
``smoothed`` (so a method that never fails anywhere has R = 1, not 0/0). Its interval is the
percentile interval of the same statistic over a cluster bootstrap of places (a clean pair and
its renditions stay together), with the same rule in each resample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from tralign.evaluation.protocol import DEFAULT_THRESHOLD
from tralign.evaluation.robustness import CLEAN, cell_table, is_robustness_run, with_cells


@dataclass
class RobustnessSummary:
    """What a robustness run gives, as tables (see the module docstring)."""

    cells: pd.DataFrame  # one row per (dataset, method, condition, severity)
    ratios: pd.DataFrame  # one row per (dataset, method)
    threshold: float = DEFAULT_THRESHOLD
    meta: dict[str, Any] = field(default_factory=dict)


def robustness_ratio(clean: tuple[int, int], cells: Sequence[tuple[int, int]]) -> tuple[float | None, bool]:
    """``(ratio, smoothed)`` from the clean ``(failures, n)`` and each grid cell's ``(failures, n)``.

    ``mean_k(f_k / n_k) / (f_c / n_c)``; with ``f_c = 0``, one pseudo-failure in the clean pairs
    and in every cell: ``mean_k((f_k + 1) / n_k) / (1 / n_c)``, ``smoothed = True``. None
    without clean pairs or cells.
    """
    f_c, n_c = clean
    cells = [(f, n) for f, n in cells if n > 0]
    if n_c <= 0 or not cells:
        return None, False
    if f_c > 0:
        return float(np.mean([f / n for f, n in cells]) / (f_c / n_c)), False
    return float(np.mean([(f + 1) / n for f, n in cells]) / (1 / n_c)), True


def _ratio_interval(
    frame: pd.DataFrame,
    grid: list[tuple[str, float]],
    threshold: float,
    cluster: str | None,
    n_resamples: int,
    seed: int,
    confidence: float,
) -> tuple[float | None, float | None]:
    """Percentile interval of :func:`robustness_ratio` over a cluster bootstrap (one data set and method)."""
    from tralign.evaluation import intervals as iv
    from tralign.evaluation.stats import failures

    labels, _ = iv.cluster_labels(frame, cluster)
    clean = (frame["cell_condition"] == CLEAN).to_numpy()
    ids = frame["pair_id"].astype(str)
    # the clean pair a row renders (a clean row is its own): only a rendition's id has the suffix
    source = np.where(clean, ids, ids.str.replace(r"@[^@]*$", "", regex=True))
    if labels is None:  # independent pairs: a pair and its renditions still share their images
        labels = source
    else:
        # a rendition is in its clean pair's cluster: by condition, the cell's label had made every
        # cell a cluster of its own, and resamples without the clean cell gave ratios of 0
        of_clean = dict(zip(source[clean], labels[clean], strict=True))
        labels = np.array([of_clean.get(s, label) for s, label in zip(source, labels, strict=True)], dtype=object)
    cluster_ids, inverse = np.unique(labels.astype(str), return_inverse=True)
    if len(cluster_ids) < 2:
        return None, None
    fail = failures(frame, threshold).astype(float)
    cell_index = {cell: i for i, cell in enumerate([(CLEAN, 0.0), *grid])}
    which = np.array(
        [cell_index.get((c, float(s)), -1) for c, s in zip(frame["cell_condition"], frame["cell_severity"], strict=True)]
    )
    keep = which >= 0
    shape = (len(cell_index), len(cluster_ids))
    f_sum, n_sum = np.zeros(shape), np.zeros(shape)
    np.add.at(f_sum, (which[keep], inverse[keep]), fail[keep])
    np.add.at(n_sum, (which[keep], inverse[keep]), 1.0)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(cluster_ids), size=(n_resamples, len(cluster_ids)))
    weights = np.stack([np.bincount(row, minlength=len(cluster_ids)) for row in draws]).astype(float)
    f_w, n_w = weights @ f_sum.T, weights @ n_sum.T  # (resamples, cells)
    with np.errstate(divide="ignore", invalid="ignore"):
        rates = np.where(n_w[:, 1:] > 0, f_w[:, 1:] / n_w[:, 1:], np.nan)
        smoothed = np.where(n_w[:, 1:] > 0, (f_w[:, 1:] + 1) / n_w[:, 1:], np.nan)
        plain = np.nanmean(rates, axis=1) / (f_w[:, 0] / n_w[:, 0])
        pseudo = np.nanmean(smoothed, axis=1) * n_w[:, 0]
    # a resample without clean pairs has no ratio (its pseudo-failure rule would say 0)
    ratio = np.where(n_w[:, 0] > 0, np.where(f_w[:, 0] > 0, plain, pseudo), np.nan)
    ratio = ratio[np.isfinite(ratio)]
    if len(ratio) == 0:
        return None, None
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(ratio, [tail, 100 - tail])
    return float(low), float(high)


RATIO_COLUMNS = [
    "dataset",
    "method",
    "clean_n",
    "clean_fail_rate",
    "grid_fail_rate",
    "ratio",
    "ratio_lo",
    "ratio_hi",
    "smoothed",
    "worst_condition",
    "worst_severity",
    "worst_fail_rate",
    "cells",
    "cells_missing",
]


def ratio_table(
    cells: pd.DataFrame,
    results: pd.DataFrame | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    cluster: str | None = "auto",
    n_resamples: int = 999,
    seed: int = 0,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """One row per (dataset, method) of :func:`cell_table`'s rows: clean and mean grid failure
    rate, the robustness ratio (and, given the ``results`` it came from, its cluster-bootstrap
    interval), the worst cell, and the ratio per condition (``ratio_<condition>``: the mean over
    that condition's severities, same rule). ``cells_missing``: cells other methods of the data
    set have and this one lacks (a run still going)."""
    scored = None
    if results is not None and not results.empty:
        scored = with_cells(results[(results["status"].astype(str) != "error") & results["gt"].notna()])
    rows = []
    for (dataset, method), frame in cells.groupby(["dataset", "method"], sort=False):
        clean = frame[frame["condition"] == CLEAN]
        grid = frame[frame["condition"] != CLEAN]
        every = cells[(cells["dataset"] == dataset) & (cells["condition"] != CLEAN)][["condition", "severity"]].drop_duplicates()
        row: dict[str, Any] = {"dataset": dataset, "method": method, "cells": len(grid), "cells_missing": len(every) - len(grid)}
        counts = [(int(f), int(n)) for f, n in zip(grid["failures"], grid["n"], strict=True)]
        if clean.empty:
            rows.append({**row, "clean_n": 0})
            continue
        f_c, n_c = int(clean["failures"].iloc[0]), int(clean["n"].iloc[0])
        row.update(clean_n=n_c, clean_fail_rate=f_c / n_c if n_c else None)
        row["grid_fail_rate"] = float(np.mean([f / n for f, n in counts if n])) if counts else None
        row["ratio"], row["smoothed"] = robustness_ratio((f_c, n_c), counts)
        if not grid.empty:
            worst = grid.sort_values(["fail_rate", "severity"], ascending=[False, False], kind="stable").iloc[0]
            row.update(
                worst_condition=worst["condition"], worst_severity=float(worst["severity"]), worst_fail_rate=worst["fail_rate"]
            )
        for condition, part in grid.groupby("condition", sort=False):
            sub = [(int(f), int(n)) for f, n in zip(part["failures"], part["n"], strict=True)]
            row[f"ratio_{condition}"] = robustness_ratio((f_c, n_c), sub)[0]
        if scored is not None and row["ratio"] is not None:
            mine = scored[(scored["dataset"] == dataset) & (scored["method"] == method)]
            present = list(zip(grid["condition"], grid["severity"].astype(float), strict=True))
            row["ratio_lo"], row["ratio_hi"] = _ratio_interval(mine, present, threshold, cluster, n_resamples, seed, confidence)
        rows.append(row)
    table = pd.DataFrame(rows)
    for column in RATIO_COLUMNS:
        if column not in table:
            table[column] = None
    extra = [c for c in table.columns if c not in RATIO_COLUMNS]
    return table[RATIO_COLUMNS + extra]


def robustness_summary(
    results: pd.DataFrame,
    threshold: float = DEFAULT_THRESHOLD,
    n_resamples: int = 999,
    seed: int = 0,
    cluster: str | None = "auto",
    ci: bool = True,
) -> RobustnessSummary:
    """The cell table and the ratio table of a run's results."""
    cells = cell_table(results, threshold, ci=ci, n_resamples=n_resamples, seed=seed, cluster=cluster)
    ratios = ratio_table(cells, results if ci else None, threshold, cluster, n_resamples, seed)
    return RobustnessSummary(cells, ratios, threshold)


def summary_record(summary: RobustnessSummary, meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON form (``tralign robustness summary``; ``docs/hooks.py`` renders it): the cells and
    ratios as records, the threshold, and the run's commands and commit."""
    meta = meta or {}
    invocations = meta.get("invocations", [])
    grids = [i.get("experiment", {}) for i in invocations]
    return {
        "kind": "tralign-robustness",
        "threshold": summary.threshold,
        "ratio_rule": RATIO_RULE,
        "datasets": {
            name: {"pairs": info.get("pairs"), "root": info.get("root")} for name, info in meta.get("datasets", {}).items()
        },
        "severities": sorted({float(s) for g in grids for s in _as_list(g.get("severities"))}),
        "commands": [i.get("command") for i in invocations],
        "git_commits": sorted({str(i.get("git_commit")) for i in invocations}),
        "cells": _records(summary.cells),
        "ratios": _records(summary.ratios),
    }


def _as_list(value: Any) -> list[Any]:
    """A stored experiment's ``severities``: a folder written before they were checked may hold a
    bare ``0.9``, which made every summary of it a TypeError."""
    if value is None:
        return []
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _plain(value: Any) -> Any:
    """A JSON-friendly scalar: NaN and NA become None, numpy scalars plain numbers."""
    if value is None or value is pd.NA:
        return None
    if hasattr(value, "item"):
        value = value.item()
    return None if isinstance(value, float) and math.isnan(value) else value


def _records(frame: pd.DataFrame) -> list[dict[str, Any]]:
    return [{k: _plain(v) for k, v in row.items()} for row in frame.to_dict(orient="records")]


#: the robustness ratio in words, for every page that shows one
RATIO_RULE = (
    "robustness ratio = mean failure rate over the grid's cells (every synthetic condition x severity, each cell "
    "weighing the same) / clean failure rate; with no clean failure, one pseudo-failure is added to the clean pairs "
    "and to every cell (marked smoothed)"
)


def summarize_run(
    run_dir: Any,
    threshold: float = DEFAULT_THRESHOLD,
    n_resamples: int = 999,
    seed: int = 0,
    cluster: str | None = "auto",
    methods: Sequence[str] = (),
    paired: bool = False,
) -> dict[str, Any]:
    """:func:`summary_record` of a run folder (of ``methods`` only, in that order, if given;
    with ``paired``, of the pairs every one of them was evaluated on: :func:`common_pairs`)."""
    from tralign.errors import TralignError
    from tralign.evaluation.store import RunStore, require_results

    results = require_results(run_dir)
    if methods:
        missing = sorted(set(methods) - set(results["method"]))
        if missing:
            raise TralignError(f"{run_dir}: no results of {', '.join(missing)}")
        order = {m: i for i, m in enumerate(methods)}
        results = results[results["method"].isin(order)]
        results = results.iloc[results["method"].map(order).argsort(kind="stable")]
    if paired:
        results = common_pairs(results)
    if not is_robustness_run(results):
        raise TralignError(f"{run_dir}: not a robustness run (it needs clean pairs and synthetic ones)")
    summary = robustness_summary(results, threshold, n_resamples, seed, cluster)
    record = summary_record(summary, RunStore(run_dir).read_meta())
    # the pairs summarised (every cell's), not the last invocation's count in meta.json (a --sample run's)
    for name, count in results.groupby("dataset", sort=False)["pair_id"].nunique().items():
        record["datasets"].setdefault(str(name), {})["pairs"] = int(count)
    record["paired"] = bool(paired)
    record["pairs_per_method"] = {str(m): int(n) for m, n in results.groupby("method", sort=False)["pair_id"].nunique().items()}
    return record


def common_pairs(results: pd.DataFrame) -> pd.DataFrame:
    """The rows of the (data set, pair) keys that every method of ``results`` has a row for: a
    method run on a ``--sample`` beside one run on every pair is then compared on the same pairs
    (the sample, in every cell)."""
    keys = results[["dataset", "pair_id"]].astype(str)
    per_key = results["method"].astype(str).groupby([keys["dataset"], keys["pair_id"]]).transform("nunique")
    return results[(per_key == results["method"].nunique()).to_numpy()]


__all__ = [
    "RATIO_COLUMNS",
    "RATIO_RULE",
    "RobustnessSummary",
    "common_pairs",
    "ratio_table",
    "robustness_ratio",
    "robustness_summary",
    "summarize_run",
    "summary_record",
]
