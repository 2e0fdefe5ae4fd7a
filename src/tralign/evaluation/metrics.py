"""Summary statistics of a run, with the thesis's definitions.

Per group of pairs with ground truth:

* ``n``: pairs attempted; ``n_estimated``: pairs with an estimate; ``coverage = n_estimated / n``;
* ``mean``, ``median``, ``rmse = sqrt(mean(e^2))`` and ``std`` (population, ``ddof=0``, so
  ``rmse^2 = mean^2 + std^2``) of the absolute error ``e = |estimate - gt|`` over the pairs
  with an estimate;
* ``fail_rate``: share of the ``n`` pairs that have no estimate or ``e > threshold``;
* ``ms_per_pair``: mean standalone cost of one alignment.

Pairs whose input could not be read (status ``error``) are not attempts of the method:
they are counted in ``n_input_errors`` and left out of everything else.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

DEFAULT_THRESHOLD = 35.0
GROUPINGS = ("condition", "sequence", "position", "tag")
SUMMARY_COLUMNS = [
    "dataset", "method", "group", "n", "n_estimated", "mean", "median", "rmse", "std",
    "fail_rate", "coverage", "ms_per_pair", "n_input_errors",
]


def _stats(frame: pd.DataFrame, threshold: float) -> dict[str, Any]:
    attempted = frame[frame["status"] != "error"]
    scored = attempted[attempted["gt"].notna()]
    errors = scored.loc[scored["status"] == "ok", "abs_error"].astype(float).to_numpy()
    n = len(scored)
    failures = (n - len(errors)) + int(np.sum(errors > threshold))
    return {
        "n": n,
        "n_estimated": int(len(errors)),
        "mean": float(np.mean(errors)) if len(errors) else None,
        "median": float(np.median(errors)) if len(errors) else None,
        "rmse": float(np.sqrt(np.mean(errors**2))) if len(errors) else None,
        "std": float(np.std(errors)) if len(errors) else None,
        "fail_rate": failures / n if n else None,
        "coverage": len(errors) / n if n else None,
        "ms_per_pair": float(attempted["runtime_ms"].astype(float).mean()) if attempted["runtime_ms"].notna().any() else None,
        "n_input_errors": int((frame["status"] == "error").sum()),
    }


def summarize(results: pd.DataFrame, by: str | None = None, threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame:
    """One row per (dataset, method, group); ``group == "all"`` is the row over all pairs."""
    rows: list[dict[str, Any]] = []
    for (dataset, method), frame in results.groupby(["dataset", "method"], sort=False):
        rows.append({"dataset": dataset, "method": method, "group": "all", **_stats(frame, threshold)})
        if by is None:
            continue
        if by == "tag":
            tags = frame["tags"].fillna("").str.split(";")
            for tag in sorted({t for ts in tags for t in ts if t}):
                rows.append({"dataset": dataset, "method": method, "group": tag, **_stats(frame[tags.apply(lambda ts: tag in ts)], threshold)})
        else:
            for value, sub in frame.groupby(frame[by].astype(str), sort=True):
                rows.append({"dataset": dataset, "method": method, "group": str(value), **_stats(sub, threshold)})
    return pd.DataFrame(rows, columns=SUMMARY_COLUMNS)
