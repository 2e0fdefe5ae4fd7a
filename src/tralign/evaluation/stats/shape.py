"""The shape of an error distribution (thesis §5.4): skewness, excess kurtosis, a verdict,
and the thesis's table of statistics per condition.

Pairs without an estimate have no error and are left out of the moments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from tralign.evaluation.metrics import DEFAULT_THRESHOLD, in_report_order, long_groups, summarize
from tralign.evaluation.stats.errors import scored

#: thesis §5.4: |skew| > 1 is highly skewed, |skew| < 0.5 approximately symmetric
SKEW_SYMMETRIC, SKEW_HIGH = 0.5, 1.0
#: excess kurtosis beyond this is called heavy- (or light-) tailed
KURTOSIS_NORMAL = 1.0


def scipy_stats() -> Any:
    """``scipy.stats``, imported on first use: the import costs about 0.8 s (scipy parses its
    docstrings), which the figures of a report (the grouping and error helpers of
    :mod:`~tralign.evaluation.stats.errors`) never need: a worker that draws them runs without it."""
    from scipy import stats as sps

    return sps


def moments(x: Sequence[float] | np.ndarray) -> tuple[float | None, float | None]:
    """Skewness and excess kurtosis with population moments (thesis §5.4).

    ``skew = m3 / m2**1.5`` and ``kurtosis = m4 / m2**2 - 3`` with ``m_k = mean((x - mean)**k)``,
    i.e. scipy's ``bias=True`` estimators. ``None`` for fewer than 3 values or constant data,
    which includes data equal up to floating-point rounding (e.g. differences ``(e + 5) - e``):
    their moments would be rounding noise (scipy warns of "catastrophic cancellation" there).
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) < 3:
        return None, None
    spread = float(np.max(np.abs(x - x.mean())))
    if spread <= 10 * np.finfo(np.float64).eps * abs(float(x.mean())) or spread == 0:  # scipy's own test, or constant
        return None, None
    return float(scipy_stats().skew(x, bias=True)), float(scipy_stats().kurtosis(x, fisher=True, bias=True))


@dataclass
class Normality:
    n: int
    skew: float | None
    kurtosis: float | None
    plausible: bool
    verdict: str


def normality(x: Sequence[float] | np.ndarray) -> Normality:
    """Skewness, excess kurtosis and a plain-words verdict on normality.

    Normality is called *plausible* when the distribution is approximately symmetric
    (``|skew| < 0.5``, the thesis's rule) and its tails are close to a normal's
    (``|excess kurtosis| < 1``). This is a rule of thumb for choosing a test, not a test.
    """
    x = np.asarray(x, dtype=np.float64)
    skew, kurt = moments(x)
    return _judge(len(x), skew, kurt)


def _judge(n: int, skew: float | None, kurt: float | None) -> Normality:
    if skew is None or kurt is None:
        return Normality(n, None, None, False, f"cannot judge: {n} values" + (" (all equal)" if n >= 3 else ""))
    if abs(skew) > SKEW_HIGH:
        shape = f"highly skewed ({'right' if skew > 0 else 'left'}, |skew| > {SKEW_HIGH:g})"
    elif abs(skew) >= SKEW_SYMMETRIC:
        shape = f"moderately skewed ({'right' if skew > 0 else 'left'})"
    else:
        shape = "approximately symmetric"
    if kurt > KURTOSIS_NORMAL:
        tails = "heavy tails"
    elif kurt < -KURTOSIS_NORMAL:
        tails = "light tails"
    else:
        tails = "normal-like tails"
    plausible = abs(skew) < SKEW_SYMMETRIC and abs(kurt) < KURTOSIS_NORMAL
    verdict = f"{shape}, {tails}: " + ("normality plausible" if plausible else "not normal")
    return Normality(n, skew, kurt, plausible, verdict)


def distribution_table(results: pd.DataFrame, by: str | None = None) -> pd.DataFrame:
    """Per (dataset, method, group): number of errors, skewness, excess kurtosis, verdict.

    Population central moments per group from one groupby (``m_k = mean((x - mean)**k)``),
    the same estimators as :func:`moments`.
    """
    columns = ["dataset", "method", "group", "n_estimated", "skew", "kurtosis", "verdict"]
    data = scored(results)
    if data.empty:
        return pd.DataFrame(columns=columns)
    long = long_groups(data, by)
    err = pd.to_numeric(long["abs_error"], errors="coerce")
    e = err.where((long["status"].astype(str) == "ok") & err.notna())
    frame = pd.DataFrame({"dataset": long["dataset"], "method": long["method"], "group": long["group"].astype(str), "e": e})
    keys = ["dataset", "method", "group"]
    dev = frame["e"] - frame.groupby(keys, sort=False)["e"].transform("mean")
    frame = frame.assign(d2=dev**2, d3=dev**3, d4=dev**4)
    agg = (
        frame.groupby(keys, sort=False)
        .agg(
            n_estimated=("e", "count"), lo=("e", "min"), hi=("e", "max"), m2=("d2", "mean"), m3=("d3", "mean"), m4=("d4", "mean")
        )
        .reset_index()
    )
    agg = in_report_order(agg, data)
    judged = []
    for n, lo, hi, m2, m3, m4 in zip(agg["n_estimated"], agg["lo"], agg["hi"], agg["m2"], agg["m3"], agg["m4"], strict=False):
        if n < 3 or hi == lo:  # as moments(): too few values, or all equal
            judged.append(_judge(int(n), None, None))
        else:
            judged.append(_judge(int(n), float(m3 / m2**1.5), float(m4 / m2**2 - 3)))
    agg["n_estimated"] = agg["n_estimated"].astype(int)
    agg["skew"] = [j.skew for j in judged]
    agg["kurtosis"] = [j.kurtosis for j in judged]
    agg["verdict"] = [j.verdict for j in judged]
    return agg[columns]


def thesis_table(results: pd.DataFrame, by: str = "condition", threshold: float = DEFAULT_THRESHOLD) -> pd.DataFrame:
    """The thesis's table layout: rows N, Mean, Median, RMSE, Std dev, Skew, Kurtosis, Fail %; one
    column per group of ``by`` plus ``All``; one block per (dataset, method)."""
    summary = summarize(results, by=by, threshold=threshold)
    dist = distribution_table(results, by=by)
    # the k-th row of a (dataset, method, group) matches the k-th: a condition called "all" repeats the key
    keys = ["dataset", "method", "group"]
    summary = summary.assign(_k=summary.groupby(keys, sort=False).cumcount())
    dist = dist.assign(_k=dist.groupby(keys, sort=False).cumcount())
    merged = summary.merge(dist[[*keys, "_k", "skew", "kurtosis"]], on=[*keys, "_k"], how="left")
    blocks = []
    for (dataset, method), frame in merged.groupby(["dataset", "method"], sort=False):
        # the overall row comes first from summarize; by position, since a condition may be called "all"
        groups = [*frame["group"].iloc[1:], "all"]
        frame = pd.concat([frame.iloc[1:], frame.iloc[:1]])
        block = pd.DataFrame(
            {
                "N": frame["n"],
                "Mean": frame["mean"],
                "Median": frame["median"],
                "RMSE": frame["rmse"],
                "Std dev": frame["std"],
                "Skew": frame["skew"],
                "Kurtosis": frame["kurtosis"],
                "Fail %": 100 * frame["fail_rate"].astype(float),
            }
        ).T
        block.columns = [*groups[:-1], "All"]
        block.insert(0, "statistic", block.index)
        block.insert(0, "method", method)
        block.insert(0, "dataset", dataset)
        blocks.append(block.reset_index(drop=True))
    return pd.concat(blocks, ignore_index=True) if blocks else pd.DataFrame()
