"""Statistics the thesis judges methods by (§5.3–5.5), beyond the summary of ``metrics``.

All errors are absolute errors ``e = |estimate - gt|`` in px, where estimates and ground
truth are shifts ``x_live - x_map`` (tralign's sign convention). A pair with no estimate is a
*failure*: it counts against every failure rate and threshold curve, but has no error, so it
is left out of moments and of paired tests (which then report how many such pairs there were).

* :func:`moments` / :func:`normality`: skewness and excess kurtosis with population moments
  (the thesis's formulas), plus a plain-words verdict using the thesis's rule of thumb.
* :func:`paired_test`, :func:`compare_methods`: one-sided Wilcoxon signed-rank test on the
  pairs where both methods produced an estimate, a paired t-test only where the differences
  look normal, the matched-pairs rank-biserial effect size, Holm correction per family, and
  bootstrap intervals of the paired differences (``tralign.evaluation.intervals``).
* :func:`select_best`: the best method of a set by the coverage-aware ranking (or a statistic).
* :func:`adjust_families`: Holm within explicit families; tests that cannot reach alpha are marked.
* :func:`threshold_curve`: share of pairs with ``e <= t`` for ``t = 0..200`` px.
* :func:`run_lengths`: per traversal, the longest run of consecutive failures.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import ConfigError
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, in_report_order, iter_groups, long_groups, rank_methods, summarize


def _sps() -> Any:
    """``scipy.stats``, imported on first use: the import costs about 0.8 s (scipy parses its
    docstrings), which the figures of a report (the grouping and error helpers of this module)
    never need: a worker that draws them runs without it."""
    from scipy import stats as sps

    return sps


#: ``alternative`` names accepted by :func:`paired_test`, in terms of ``d = e_method - e_baseline``
ALTERNATIVES = {
    "method-smaller": "less",  # the method (second) has smaller errors: the thesis's h1
    "less": "less",
    "method-larger": "greater",
    "greater": "greater",
    "two-sided": "two-sided",
}
#: thesis §5.4: |skew| > 1 is highly skewed, |skew| < 0.5 approximately symmetric
SKEW_SYMMETRIC, SKEW_HIGH = 0.5, 1.0
#: excess kurtosis beyond this is called heavy- (or light-) tailed
KURTOSIS_NORMAL = 1.0


# --- grouping ----------------------------------------------------------------------------


def scored(results: pd.DataFrame) -> pd.DataFrame:
    """Attempted pairs with ground truth: input errors are not attempts (as in ``metrics``)."""
    return results[(results["status"] != "error") & results["gt"].notna()]


def errors_of(frame: pd.DataFrame) -> np.ndarray:
    """Absolute errors of the pairs with an estimate (failures by no-estimate are excluded)."""
    ok = frame[(frame["status"] == "ok") & frame["abs_error"].notna()]
    return ok["abs_error"].astype(float).to_numpy()


def failures(frame: pd.DataFrame, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """Boolean per row: no estimate, or ``e > threshold`` (the ``metrics`` definition)."""
    err = frame["abs_error"].astype(float).to_numpy()
    has = (frame["status"] == "ok").to_numpy() & ~np.isnan(err)
    return ~has | (np.where(has, err, 0.0) > threshold)


# --- distribution shape ------------------------------------------------------------------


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
    return float(_sps().skew(x, bias=True)), float(_sps().kurtosis(x, fisher=True, bias=True))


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
    for n, lo, hi, m2, m3, m4 in zip(agg["n_estimated"], agg["lo"], agg["hi"], agg["m2"], agg["m3"], agg["m4"]):
        if n < 3 or hi == lo:  # as moments(): too few values, or all equal
            judged.append(_judge(int(n), None, None))
        else:
            judged.append(_judge(int(n), float(m3 / m2**1.5), float(m4 / m2**2 - 3)))
    agg["n_estimated"] = agg["n_estimated"].astype(int)
    agg["skew"] = [j.skew for j in judged]
    agg["kurtosis"] = [j.kurtosis for j in judged]
    agg["verdict"] = [j.verdict for j in judged]
    return agg[columns]


# --- paired tests ------------------------------------------------------------------------


@dataclass
class PairedResult:
    """A paired comparison of ``method`` against ``baseline`` on one group of pairs.

    ``n`` pairs where both have an estimate (the test's sample); ``only_baseline`` /
    ``only_method``: pairs where just one of them has one; ``neither``: where both failed.
    ``d = e_method - e_baseline``; ``w`` and ``p`` are scipy's Wilcoxon statistic and p-value
    (for a one-sided test ``w`` is the sum of ranks of positive ``d``, for two-sided the
    smaller rank sum); ``effect`` is the matched-pairs rank-biserial correlation
    ``(R+ - R-) / (R+ + R-)`` in [-1, 1], negative when the method's errors are smaller.

    ``family``: the Holm family the row was adjusted in (one per data set and grouping);
    ``min_p``: the smallest p-value the exact test can give at this ``n`` (``0.5**n`` one-sided);
    rows with ``min_p > alpha`` cannot reach significance, are marked ``reachable = False`` and
    left out of their family (they can never be rejected, so leaving them out keeps the
    family-wise error rate). ``fail_diff``: failure rate of the method minus the baseline's on
    the pairs both attempted, ``[fail_diff_lo, fail_diff_hi]`` its bootstrap interval;
    ``[median_diff_lo, median_diff_hi]`` the interval of ``median_diff``; ``verdict`` claims a
    difference only where an interval excludes 0.
    """

    dataset: str
    group: str
    baseline: str
    method: str
    alternative: str
    n: int
    only_baseline: int
    only_method: int
    neither: int
    n_zero: int
    median_baseline: float | None
    median_method: float | None
    median_diff: float | None
    w: float | None
    p: float | None
    effect: float | None
    diff_normal: bool
    diff_verdict: str
    t: float | None
    p_t: float | None
    cohen_dz: float | None
    p_holm: float | None = None
    note: str = ""
    family: str = ""
    min_p: float | None = None
    reachable: bool = True
    fail_baseline: float | None = None
    fail_method: float | None = None
    fail_diff: float | None = None
    fail_diff_lo: float | None = None
    fail_diff_hi: float | None = None
    median_diff_lo: float | None = None
    median_diff_hi: float | None = None
    ci_clusters: str = ""
    verdict: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def rank_biserial(d: np.ndarray) -> float | None:
    """Matched-pairs rank-biserial correlation of differences ``d`` (zeros dropped)."""
    d = np.asarray(d, dtype=np.float64)
    d = d[d != 0]
    if len(d) == 0:
        return None
    ranks = _sps().rankdata(np.abs(d))
    r_plus, r_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    return float((r_plus - r_minus) / (r_plus + r_minus))


def paired_test(e_baseline: np.ndarray, e_method: np.ndarray, alternative: str = "method-smaller") -> dict[str, Any]:
    """Wilcoxon signed-rank (and, where plausible, paired t) on matched error vectors.

    ``alternative`` is about ``d = e_method - e_baseline``: ``method-smaller`` (default, the
    thesis's h1: the second method improves on the reference) tests ``median(d) < 0``,
    ``method-larger`` tests ``median(d) > 0``; scipy's ``less``/``greater``/``two-sided`` work too.
    Zero differences are dropped (Wilcoxon's original treatment) and counted in ``n_zero``.
    """
    if alternative not in ALTERNATIVES:
        raise ConfigError(f"alternative must be one of {', '.join(ALTERNATIVES)}, not {alternative!r}")
    alt = ALTERNATIVES[alternative]
    a, b = np.asarray(e_baseline, np.float64), np.asarray(e_method, np.float64)
    if a.shape != b.shape:
        raise ValueError("paired error vectors must have the same length")
    d = b - a
    out: dict[str, Any] = {
        "n": len(d),
        "n_zero": int(np.sum(d == 0)),
        "median_baseline": float(np.median(a)) if len(a) else None,
        "median_method": float(np.median(b)) if len(b) else None,
        "median_diff": float(np.median(d)) if len(d) else None,
        "w": None,
        "p": None,
        "effect": rank_biserial(d),
        "t": None,
        "p_t": None,
        "cohen_dz": None,
        "note": "",
    }
    norm = normality(d)
    out["diff_normal"], out["diff_verdict"] = norm.plausible, f"differences: {norm.verdict}"
    if np.count_nonzero(d) == 0:
        out["note"] = "no non-zero differences: Wilcoxon test not defined"
        return out
    res = _sps().wilcoxon(b, a, zero_method="wilcox", alternative=alt)
    out["w"], out["p"] = float(res.statistic), float(res.pvalue)
    if norm.plausible and len(d) >= 3 and np.std(d) > 0:
        t = _sps().ttest_rel(b, a, alternative=alt)
        out["t"], out["p_t"] = float(t.statistic), float(t.pvalue)
        out["cohen_dz"] = float(np.mean(d) / np.std(d, ddof=1))
    return out


def holm(pvalues: Sequence[float | None]) -> list[float | None]:
    """Holm–Bonferroni adjusted p-values (step-down, monotone, capped at 1); ``None`` kept."""
    idx = [i for i, p in enumerate(pvalues) if p is not None and not np.isnan(p)]
    m = len(idx)
    adjusted: list[float | None] = [None] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(sorted(idx, key=lambda i: pvalues[i])):  # type: ignore[arg-type, return-value]
        running = max(running, min(1.0, (m - rank) * float(pvalues[i])))  # type: ignore[arg-type]
        adjusted[i] = running
    return adjusted


def min_p_value(n_nonzero: int, alternative: str = "method-smaller") -> float | None:
    """Smallest p the exact signed-rank test can give with ``n_nonzero`` differences: every
    rank on one side, probability ``0.5**n`` (twice that two-sided). ``n = 5`` gives 0.031."""
    if n_nonzero <= 0:
        return None
    one = 0.5**n_nonzero
    return min(1.0, 2 * one) if ALTERNATIVES.get(alternative, alternative) == "two-sided" else one


def adjust_families(rows: Sequence[PairedResult], alpha: float = 0.05) -> None:
    """Holm-adjust ``p`` within each ``family``, in place; rows that cannot reach ``alpha`` at
    their ``n`` are marked and kept out of the family's count."""
    families: dict[str, list[PairedResult]] = {}
    for row in rows:
        families.setdefault(row.family, []).append(row)
    for members in families.values():
        testable = []
        for row in members:
            row.reachable = row.min_p is not None and row.min_p <= alpha
            if row.reachable:
                testable.append(row)
            else:
                row.p_holm = None
                if row.min_p is not None:
                    reason = f"cannot reach alpha={alpha:g} with n={row.n - row.n_zero} (smallest possible p {row.min_p:.2g})"
                    row.note = f"{row.note}; {reason}" if row.note else reason
        for row, adj in zip(testable, holm([r.p for r in testable])):
            row.p_holm = adj


def _verdict(row: PairedResult) -> str:
    said = []
    if row.fail_diff_hi is not None and row.fail_diff_hi < 0:
        said.append("fewer failures")
    elif row.fail_diff_lo is not None and row.fail_diff_lo > 0:
        said.append("more failures")
    if row.median_diff_hi is not None and row.median_diff_hi < 0:
        said.append("smaller errors")
    elif row.median_diff_lo is not None and row.median_diff_lo > 0:
        said.append("larger errors")
    return f"{row.method}: " + ", ".join(said) if said else "no difference beyond noise"


def _keyed(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.set_index("pair_id")


def compare_pair(
    results: pd.DataFrame,
    baseline: str,
    method: str,
    by: str | None = None,
    alternative: str = "method-smaller",
    threshold: float = DEFAULT_THRESHOLD,
    cluster: str | None = "auto",
    n_resamples: int | None = None,
    seed: int = 0,
    confidence: float = 0.95,
) -> list[PairedResult]:
    """Paired comparison of two methods, per dataset and group, on the pairs both attempted.

    Besides the Wilcoxon test, bootstrap intervals (resampling ``cluster``, by default the
    places where the data set names them) of the failure-rate difference and of the median
    error difference; Holm families are set by :func:`compare_methods` / :func:`adjust_families`.
    """
    from tralign.evaluation import intervals as iv

    reps = n_resamples or iv.DEFAULT_RESAMPLES
    data = scored(results)
    out: list[PairedResult] = []
    for dataset, frame in data.groupby("dataset", sort=False):
        base = frame[frame["method"] == baseline]
        meth = frame[frame["method"] == method]
        if base.empty or meth.empty:
            continue
        common = base[["pair_id"]].merge(meth[["pair_id"]], on="pair_id")["pair_id"]
        # grouping follows the baseline's rows; the pair's condition/position is the same for both
        base = _keyed(base).loc[common].reset_index()
        meth_k = _keyed(meth)
        groups = list(iter_groups(base, by))
        if len(groups) == 2:
            groups = groups[:1]  # a single group is "all" again: testing it twice would only weaken Holm
        for group, sub in groups:
            m = meth_k.loc[sub["pair_id"]]
            has_a = (sub["status"] == "ok").to_numpy() & sub["abs_error"].notna().to_numpy()
            has_b = (m["status"] == "ok").to_numpy() & m["abs_error"].notna().to_numpy()
            both = has_a & has_b
            e_a, e_b = sub["abs_error"].to_numpy(float), m["abs_error"].to_numpy(float)
            res = paired_test(e_a[both], e_b[both], alternative)
            row = PairedResult(
                dataset=str(dataset),
                group=group,
                baseline=baseline,
                method=method,
                alternative=alternative,
                only_baseline=int(np.sum(has_a & ~has_b)),
                only_method=int(np.sum(has_b & ~has_a)),
                neither=int(np.sum(~has_a & ~has_b)),
                **res,
            )
            row.family = f"{dataset}: all pairs" if group == "all" else f"{dataset}: by {by}"
            row.min_p = min_p_value(row.n - row.n_zero, alternative)
            labels, name = iv.cluster_labels(sub, cluster)
            fail_a, fail_b = failures(sub, threshold), failures(m, threshold)
            fail_d = fail_b.astype(float) - fail_a.astype(float)
            if len(fail_d):
                row.fail_baseline, row.fail_method = float(fail_a.mean()), float(fail_b.mean())
                row.fail_diff = float(fail_d.mean())
            f_ci = iv.bootstrap_interval(fail_d, "mean", labels, confidence=confidence, n_resamples=reps, seed=seed)
            d_ci = iv.bootstrap_interval(
                e_b[both] - e_a[both],
                "median",
                None if labels is None else labels[both],
                confidence=confidence,
                n_resamples=reps,
                seed=seed,
            )
            row.fail_diff_lo, row.fail_diff_hi = f_ci.low, f_ci.high
            row.median_diff_lo, row.median_diff_hi = d_ci.low, d_ci.high
            n_clusters = len(sub) if labels is None else len(pd.unique(labels))
            row.ci_clusters = f"{n_clusters} {name.split(' ')[0]}"
            row.verdict = _verdict(row)
            out.append(row)
    return out


def select_best(
    results: pd.DataFrame,
    candidates: Sequence[str],
    statistic: str = "rank",
    threshold: float = DEFAULT_THRESHOLD,
) -> dict[str, str]:
    """Per dataset, the best candidate over all pairs (thesis §1.2's "best reference").

    ``rank`` (default): :func:`metrics.rank_methods`' coverage-aware rule (failure rate, then
    median error; :data:`metrics.RANKING_RULE`). Or the lowest value of a column of
    ``metrics.summarize`` (``mean``, ``median``, ``rmse``, ``std``, ``fail_rate``); those
    error statistics ignore pairs without an estimate, so a method that abstains can win.
    Ties go to the earlier candidate; methods without errors lose.
    """
    summary = summarize(results[results["method"].isin(candidates)], threshold=threshold)
    order = {m: i for i, m in enumerate(candidates)}
    if statistic == "rank":
        summary = summary.assign(_o=summary["method"].map(order)).sort_values("_o", kind="stable")
        ranked = rank_methods(summary.drop(columns="_o"))
        return {str(d): str(f.sort_values("rank").iloc[0]["method"]) for d, f in ranked.groupby("dataset", sort=False)}
    if statistic not in summary.columns or statistic in ("dataset", "method", "group"):
        raise ConfigError(f"cannot select by {statistic!r}; use rank, mean, median, rmse, std or fail_rate")
    best: dict[str, str] = {}
    for dataset, frame in summary.groupby("dataset", sort=False):
        frame = frame.assign(_v=frame[statistic].astype(float).fillna(np.inf), _o=frame["method"].map(order))
        best[str(dataset)] = str(frame.sort_values(["_v", "_o"]).iloc[0]["method"])
    return best


def compare_methods(
    results: pd.DataFrame,
    baselines: Sequence[str],
    methods: Sequence[str],
    by: str | None = None,
    alternative: str = "method-smaller",
    select: str = "rank",
    best_method_only: bool = False,
    threshold: float = DEFAULT_THRESHOLD,
    alpha: float = 0.05,
    cluster: str | None = "auto",
    n_resamples: int | None = None,
    seed: int = 0,
) -> list[PairedResult]:
    """Compare methods against a baseline, with Holm correction within each family.

    Several ``baselines``: the best of them per dataset by ``select`` is the reference (the
    thesis's "best reference"); several ``methods``: each is compared, or with
    ``best_method_only`` only the best one ("best proposed vs best reference"). A family is
    one data set's overall rows, or one data set's rows of the ``by`` grouping: the per-group
    tests never dilute the overall one (see :func:`adjust_families`).
    """
    known = set(results["method"].unique())
    missing = [m for m in [*baselines, *methods] if m not in known]
    if missing:
        raise ConfigError(f"method(s) not in this run: {', '.join(missing)}; the run has: {', '.join(sorted(known))}")
    if not baselines or not methods:
        raise ConfigError("name at least one baseline and one method")
    best_base = select_best(results, list(baselines), select, threshold)
    best_meth = select_best(results, list(methods), select, threshold) if best_method_only else None
    rows: list[PairedResult] = []
    for dataset, frame in results.groupby("dataset", sort=False):
        base = best_base.get(str(dataset))
        if base is None:
            continue
        chosen = [best_meth[str(dataset)]] if best_meth else [m for m in methods if m != base]
        for meth in chosen:
            rows.extend(
                compare_pair(
                    frame,
                    base,
                    meth,
                    by=by,
                    alternative=alternative,
                    threshold=threshold,
                    cluster=cluster,
                    n_resamples=n_resamples,
                    seed=seed,
                )
            )
    adjust_families(rows, alpha)
    return rows


def paired_frame(rows: Sequence[PairedResult]) -> pd.DataFrame:
    return pd.DataFrame([r.as_dict() for r in rows], columns=list(PairedResult.__dataclass_fields__))


# --- curves and sequences ----------------------------------------------------------------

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
    return pd.DataFrame(rows)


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
