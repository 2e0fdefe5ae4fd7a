"""Failure curves over thresholds and failures in a row along a traversal (BearNav's plots,
the thesis's sequences)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from tralign.evaluation.metrics import DEFAULT_THRESHOLD
from tralign.evaluation.stats.errors import errors_of, failures, scored

DEFAULT_THRESHOLDS = np.arange(0, 201, 1.0)


def threshold_curve(results: pd.DataFrame, thresholds: Sequence[float] | np.ndarray = DEFAULT_THRESHOLDS) -> pd.DataFrame:
    """Per (dataset, method, threshold ``t``): share of pairs with an estimate and ``e <= t``.

    ``fail_rate = 1 - success`` matches ``metrics``' failure at that threshold; pairs
    without an estimate never succeed, so a curve may stay below 1 (BearNav's plots).
    """
    t = np.asarray(thresholds, dtype=np.float64)
    rows = []
    for (dataset, method), frame in scored(results).groupby(["dataset", "method"], sort=False):
        e = errors_of(frame)
        n = len(frame)
        if n == 0:
            continue
        success = np.searchsorted(np.sort(e), t, side="right") / n
        rows.append(
            pd.DataFrame(
                {"dataset": dataset, "method": method, "threshold": t, "success": success, "fail_rate": 1 - success, "n": n}
            )
        )
    if not rows:
        return pd.DataFrame(columns=["dataset", "method", "threshold", "success", "fail_rate", "n"])
    return pd.concat(rows, ignore_index=True)


def longest_run(flags: Sequence[bool] | np.ndarray) -> int:
    """Length of the longest run of consecutive ``True`` values."""
    best = cur = 0
    for f in flags:
        cur = cur + 1 if f else 0
        best = max(best, cur)
    return best


def run_lengths(results: pd.DataFrame, threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame:
    """Per (dataset, method, traversal): pairs, failures and the longest run of consecutive failures.

    A traversal is a ``sequence``; its pairs are taken in ``position`` order (pair id when no
    position is known). Failure is ``metrics``' definition: no estimate or ``e > threshold``.
    """
    frame = scored(results)
    columns = ["dataset", "method", "sequence", "n", "failures", "longest_run"]
    if frame.empty:
        return pd.DataFrame(columns=columns)
    # one sort and a few grouped cumulative sums instead of a Python loop per traversal
    frame = pd.DataFrame(
        {
            "dataset": frame["dataset"].to_numpy(),
            "method": frame["method"].to_numpy(),
            "sequence": frame["sequence"].fillna("").astype(str).to_numpy(),
            "_p": pd.to_numeric(frame["position"], errors="coerce").to_numpy(),
            "pair_id": frame["pair_id"].to_numpy(),
            "fail": failures(frame, threshold),
        }
    )
    frame["_dm"] = frame.groupby(["dataset", "method"], sort=False, dropna=False).ngroup()  # first-appearance order
    frame = frame.sort_values(["_dm", "sequence", "_p", "pair_id"], kind="stable")
    keys = ["_dm", "sequence"]
    # a run is the failures after the last success: number the runs by counting successes
    frame["_run"] = (~frame["fail"]).astype(int).groupby([frame[k] for k in keys]).cumsum()
    lengths = frame[frame["fail"]].groupby([*keys, "_run"]).size().groupby(level=keys).max()
    out = frame.groupby(keys, sort=True).agg(
        dataset=("dataset", "first"), method=("method", "first"), n=("fail", "size"), failures=("fail", "sum")
    )
    out["longest_run"] = lengths.reindex(out.index).fillna(0).astype(int)
    out = out.reset_index()
    out["sequence"] = out["sequence"].replace("", "(none)")
    out["failures"] = out["failures"].astype(int)
    return out[columns]


def sequence_kpis(results: pd.DataFrame, threshold: float = DEFAULT_THRESHOLD, ks: Sequence[int] = (1, 2, 3, 5)) -> pd.DataFrame:
    """Per (dataset, method): traversals, the longest failure run over all traversals and the
    share of traversals with a run of at least ``k`` consecutive failures, for each ``k``."""
    runs = run_lengths(results, threshold)
    rows = []
    for (dataset, method), frame in runs.groupby(["dataset", "method"], sort=False):
        row: dict[str, Any] = {
            "dataset": dataset,
            "method": method,
            "traversals": len(frame),
            "max_run": int(frame["longest_run"].max()),
            "mean_longest_run": float(frame["longest_run"].mean()),
        }
        for k in ks:
            row[f"share_run_ge_{k}"] = float((frame["longest_run"] >= k).mean())
        rows.append(row)
    # no scored pair at all (a run without ground truth): no rows, but the columns all the same
    columns = ["dataset", "method", "traversals", "max_run", "mean_longest_run", *(f"share_run_ge_{k}" for k in ks)]
    return pd.DataFrame(rows, columns=columns)
