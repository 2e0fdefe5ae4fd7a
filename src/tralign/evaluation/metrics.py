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

from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import ConfigError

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
        for group, sub in iter_groups(frame, by):
            rows.append({"dataset": dataset, "method": method, "group": group, **_stats(sub, threshold)})
    return pd.DataFrame(rows, columns=SUMMARY_COLUMNS)


def iter_groups(frame: pd.DataFrame, by: str | None) -> Iterator[tuple[str, pd.DataFrame]]:
    """``("all", frame)`` then one sub-frame per value of ``by`` (numbers in numeric order)."""
    yield "all", frame
    if by is None:
        return
    if by not in GROUPINGS:
        raise ConfigError(f"cannot group by {by!r}; use one of {', '.join(GROUPINGS)}")
    if by == "tag":
        tags = frame["tags"].fillna("").astype(str).str.split(";")
        for tag in sorted({t for ts in tags for t in ts if t}):
            yield tag, frame[tags.apply(lambda ts, tag=tag: tag in ts)]
        return
    keys = frame[by].astype(str)
    # numeric positions sort as numbers, not as strings ("10" after "9")
    values = sorted(keys.unique(), key=lambda v: (0, float(v), v) if _is_number(v) else (1, 0.0, v))
    for value in values:
        yield value, frame[keys == value]


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True

