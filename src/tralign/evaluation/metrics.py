"""Summary statistics of a run, with the thesis's definitions.

Per group of pairs with ground truth:

* ``n``: pairs attempted; ``n_estimated``: pairs with an estimate; ``coverage = n_estimated / n``;
* ``mean``, ``median``, ``rmse = sqrt(mean(e^2))`` and ``std`` (population, ``ddof=0``, so
  ``rmse^2 = mean^2 + std^2``) of the absolute error ``e = |estimate - gt|`` over the pairs
  with an estimate;
* ``fail_rate``: share of the ``n`` pairs that have no estimate or ``e > threshold``;
* ``ms_per_pair``: mean standalone cost of one alignment;
* optionally (``ci=True``) bootstrap intervals of ``fail_rate``, ``median`` and ``mean``.

Methods are ranked by :func:`rank_methods` (:data:`RANKING_RULE`), never by mean error alone.

Pairs whose input could not be read (status ``error``) are not attempts of the method:
they are counted in ``n_input_errors`` and left out of everything else.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import ConfigError
from tralign.evaluation.protocol import DEFAULT_THRESHOLD, GROUPINGS, track_of
from tralign.evaluation.protocol import RANKING_RULE as RANKING_RULE  # (re-exported: pages name it beside rank_methods)

SUMMARY_COLUMNS = [
    "dataset",
    "method",
    "group",
    "n",
    "n_estimated",
    "mean",
    "median",
    "rmse",
    "std",
    "fail_rate",
    "coverage",
    "ms_per_pair",
    "n_input_errors",
]


#: the overall group while grouping: a condition may itself be called "all"
_OVERALL = "\x00all"


def _long_groups(results: pd.DataFrame, by: str | None) -> pd.DataFrame:
    """``results`` with a ``group`` column: every row once as ``"all"``, and once per value of
    ``by`` (a pair with several tags once per tag), so that one groupby makes every row."""
    frames = [results.assign(group=_OVERALL)]
    if by is None:
        return frames[0]
    if by not in GROUPINGS:
        raise ConfigError(f"cannot group by {by!r}; use one of {', '.join(GROUPINGS)}")
    if by == "tag":
        tags = results["tags"].fillna("").astype(str).str.split(";").rename("group")
        exploded = results.join(tags).explode("group")
        frames.append(exploded[exploded["group"].astype(str) != ""])
    else:
        frames.append(results.assign(group=results[by].astype(str)))
    return pd.concat(frames, ignore_index=True)


def _group_order(values: pd.Series) -> list[str]:
    """``all`` first, then numbers in numeric order ("10" after "9"), then text."""
    rest = [v for v in values.unique() if v != _OVERALL]
    return [_OVERALL, *sorted(rest, key=_sort_key)]


def _sort_key(v: str) -> tuple[int, float, str]:
    return (0, float(v), v) if _is_number(v) else (1, 0.0, v)


def long_groups(results: pd.DataFrame, by: str | None) -> pd.DataFrame:
    """Every row once for the overall group and once per group of ``by`` (column ``group``);
    aggregate it with one groupby, then put the rows in order with :func:`in_report_order`."""
    return _long_groups(results, by)


def in_report_order(agg: pd.DataFrame, results: pd.DataFrame) -> pd.DataFrame:
    """Aggregated (dataset, method, group) rows in first-appearance order of (dataset, method),
    the overall group first (named ``all``), then the groups in numeric/text order."""
    key = agg["dataset"].astype(str) + "\x1f" + agg["method"].astype(str)
    first = {k: i for i, k in enumerate((results["dataset"].astype(str) + "\x1f" + results["method"].astype(str)).unique())}
    rank = {g: i for i, g in enumerate(_group_order(agg["group"].astype(str)))}
    agg = agg.assign(_k=key.map(first), _g=agg["group"].astype(str).map(rank)).sort_values(["_k", "_g"], kind="stable")
    agg = agg.drop(columns=["_k", "_g"]).reset_index(drop=True)
    agg["group"] = agg["group"].astype(str).replace(_OVERALL, "all")
    return agg


def check_threshold(threshold: float) -> None:
    """A ConfigError unless the failure threshold is a finite number of px > 0: ``nan`` counted
    only the pairs without an estimate as failures, ``-5`` all of them."""
    if not isinstance(threshold, numbers.Real) or isinstance(threshold, bool) or not 0 < threshold < math.inf:
        raise ConfigError(f"the failure threshold must be a finite number of px > 0, not {threshold!r}")


def summarize(
    results: pd.DataFrame,
    by: str | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    ci: bool = False,
    cluster: str | None = "auto",
    n_resamples: int | None = None,
    seed: int = 0,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """One row per (dataset, method, group); ``group == "all"`` is the row over all pairs.

    All groups come from one vectorised groupby (a report on thousands of pairs has thousands
    of groups). With ``ci``, bootstrap intervals of the failure rate, median and mean are
    added per row (``*_lo`` / ``*_hi``, see :func:`add_intervals`).
    """
    check_threshold(threshold)
    long = _long_groups(results, by)
    status = long["status"].astype(str)
    attempted = status != "error"
    is_scored = attempted & long["gt"].notna()
    err = pd.to_numeric(long["abs_error"], errors="coerce")
    est = is_scored & (status == "ok") & err.notna()
    e = err.where(est)
    cols = pd.DataFrame(
        {
            "dataset": long["dataset"],
            "method": long["method"],
            "group": long["group"].astype(str),
            "scored": is_scored.astype(int),
            "est": est.astype(int),
            "e": e,
            "e2": e**2,
            "fail": (is_scored & (~est | (e > threshold))).astype(int),
            "ms": pd.to_numeric(long["runtime_ms"], errors="coerce").where(attempted),
            "input_error": (status == "error").astype(int),
        }
    )
    grouped = cols.groupby(["dataset", "method", "group"], sort=False)
    agg = grouped.agg(
        n=("scored", "sum"),
        n_estimated=("est", "sum"),
        mean=("e", "mean"),
        median=("e", "median"),
        ms_per_pair=("ms", "mean"),
        n_input_errors=("input_error", "sum"),
        failures=("fail", "sum"),
        mean_e2=("e2", "mean"),
    )
    agg["std"] = grouped["e"].std(ddof=0)
    agg = agg.reset_index()
    n = agg["n"].astype(float).where(agg["n"] > 0)
    agg["rmse"] = np.sqrt(agg["mean_e2"])
    agg["fail_rate"] = agg["failures"] / n
    agg["coverage"] = agg["n_estimated"] / n
    summary = in_report_order(agg, results)[SUMMARY_COLUMNS]
    if ci:
        summary = add_intervals(
            summary, results, by, threshold, cluster=cluster, n_resamples=n_resamples, seed=seed, confidence=confidence
        )
    return summary


CI_COLUMNS = ["fail_rate_lo", "fail_rate_hi", "median_lo", "median_hi", "mean_lo", "mean_hi", "ci_clusters"]


def add_intervals(
    summary: pd.DataFrame,
    results: pd.DataFrame,
    by: str | None,
    threshold: float = DEFAULT_THRESHOLD,
    cluster: str | None = "auto",
    n_resamples: int | None = None,
    seed: int = 0,
    confidence: float = 0.95,
) -> pd.DataFrame:
    """``summary`` plus bootstrap intervals per row: failure rate over the ``n`` pairs, median and
    mean |error| over the pairs with an estimate. ``cluster`` (default ``auto``: places where the
    data set names them) is what is resampled; ``ci_clusters`` says how many were resampled."""
    from tralign.evaluation import intervals as iv

    reps = n_resamples or iv.DEFAULT_RESAMPLES
    long = _long_groups(results, by)
    long = long[(long["status"].astype(str) != "error") & long["gt"].notna()]
    parts = {k: f for k, f in long.groupby(["dataset", "method", "group"], sort=False)}
    out: dict[str, list[Any]] = {c: [] for c in CI_COLUMNS}
    seen: set[tuple[str, str]] = set()
    for row in summary.itertuples(index=False):
        # the first "all" row of a method is the overall one (a condition may be called "all" too)
        key = (row.dataset, row.method, str(row.group))
        overall = key[2] == "all" and (key[0], key[1]) not in seen
        seen.add((key[0], key[1]))
        frame = parts.get((row.dataset, row.method, _OVERALL if overall else str(row.group)))
        if frame is None or frame.empty:
            for c in CI_COLUMNS:
                out[c].append(None)
            continue
        labels, name = iv.cluster_labels(frame, cluster)
        err = pd.to_numeric(frame["abs_error"], errors="coerce")
        has = (frame["status"].astype(str) == "ok").to_numpy() & err.notna().to_numpy()
        e = err.to_numpy(float)
        fail = (~has | (np.where(has, e, 0.0) > threshold)).astype(float)
        lab_est = None if labels is None else labels[has]
        measured: tuple[tuple[str, np.ndarray, np.ndarray | None, iv.Statistic], ...] = (
            ("fail_rate", fail, labels, "mean"),
            ("median", e[has], lab_est, "median"),
            ("mean", e[has], lab_est, "mean"),
        )
        for stat, values, lab, what in measured:
            interval = iv.bootstrap_interval(values, what, lab, confidence=confidence, n_resamples=reps, seed=seed)
            out[f"{stat}_lo"].append(interval.low)
            out[f"{stat}_hi"].append(interval.high)
        n_clusters = len(frame) if labels is None else len(pd.unique(labels))
        out["ci_clusters"].append(f"{n_clusters} {name.split(' ')[0]}")
    return summary.assign(**out)


def overall_rows(summary: pd.DataFrame) -> np.ndarray:
    """Whether each row of a summary is a method's overall row: its first ``group == "all"`` row
    (a condition may be called "all" too; :func:`summarize` puts the overall row first)."""
    is_all = (summary["group"].astype(str) == "all").to_numpy()
    first = ~summary[["dataset", "method"]].assign(_a=is_all).duplicated(keep="first").to_numpy()
    flags: np.ndarray = is_all & first
    return flags


def rank_methods(summary: pd.DataFrame) -> pd.DataFrame:
    """The overall (``group == "all"``) rows of a summary with a ``rank`` column (1 = best) per dataset.

    Coverage-aware: failure rate first (missing estimates count as failures), median |error|
    second, higher coverage third, then the order the methods appear in. Methods of another
    track (``fuse [multi-experience]``, :func:`~tralign.evaluation.protocol.track_of`) are ranked
    among their track: a map with experiences is not the single pair's competitor.
    """
    rows = summary[overall_rows(summary)].copy()
    rows["_o"] = np.arange(len(rows))
    rows["_f"] = rows["fail_rate"].astype(float).fillna(np.inf)
    rows["_m"] = rows["median"].astype(float).fillna(np.inf)
    rows["_c"] = -rows["coverage"].astype(float).fillna(0.0)
    rows = rows.sort_values(["_f", "_m", "_c", "_o"], kind="stable")
    rows["rank"] = rows.groupby([rows["dataset"], rows["method"].map(track_of)], sort=False).cumcount() + 1
    return rows.sort_values("_o").drop(columns=["_o", "_f", "_m", "_c"]).reset_index(drop=True)


def iter_groups(frame: pd.DataFrame, by: str | None) -> Iterator[tuple[str, pd.DataFrame]]:
    """``("all", frame)`` then one sub-frame per value of ``by`` (numbers in numeric order)."""
    yield "all", frame
    names = group_names(frame, by)  # checks ``by`` first
    if by is None:
        return
    if by == "tag":
        tags = frame["tags"].fillna("").astype(str).str.split(";")
        for tag in names:
            yield tag, frame[tags.apply(lambda ts, tag=tag: tag in ts)]
        return
    keys = frame[by].astype(str)
    for value in names:
        yield value, frame[keys == value]


def group_names(frame: pd.DataFrame, by: str | None) -> list[str]:
    """The groups :func:`iter_groups` yields after ``all``, in its order, without their frames."""
    if by is None:
        return []
    if by not in GROUPINGS:
        raise ConfigError(f"cannot group by {by!r}; use one of {', '.join(GROUPINGS)}")
    if by == "tag":
        tags = frame["tags"].fillna("").astype(str).str.split(";")
        return sorted({t for ts in tags for t in ts if t})
    # numeric positions sort as numbers, not as strings ("10" after "9")
    return sorted(frame[by].astype(str).unique(), key=_sort_key)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
