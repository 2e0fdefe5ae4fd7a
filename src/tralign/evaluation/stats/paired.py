"""Paired comparison of methods on the same pairs (thesis §5.5).

One-sided Wilcoxon signed-rank test on the pairs where both methods produced an estimate
(pairs where only one did are counted), a paired t-test only where the differences look
normal, the matched-pairs rank-biserial effect size, Holm correction per family, and
bootstrap intervals (:mod:`tralign.evaluation.intervals`) of the paired differences; the best
method of a set by the coverage-aware ranking.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

from tralign.errors import ConfigError
from tralign.evaluation.metrics import DEFAULT_THRESHOLD, iter_groups, rank_methods, summarize
from tralign.evaluation.stats.errors import failures, scored
from tralign.evaluation.stats.shape import normality, scipy_stats

#: ``alternative`` names accepted by :func:`paired_test`, in terms of ``d = e_method - e_baseline``
ALTERNATIVES = {
    "method-smaller": "less",  # the method (second) has smaller errors: the thesis's h1
    "less": "less",
    "method-larger": "greater",
    "greater": "greater",
    "two-sided": "two-sided",
}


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
    ranks = scipy_stats().rankdata(np.abs(d))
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
    res = scipy_stats().wilcoxon(b, a, zero_method="wilcox", alternative=alt)
    out["w"], out["p"] = float(res.statistic), float(res.pvalue)
    if norm.plausible and len(d) >= 3 and np.std(d) > 0:
        t = scipy_stats().ttest_rel(b, a, alternative=alt)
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
        for row, adj in zip(testable, holm([r.p for r in testable]), strict=False):
            row.p_holm = adj


def too_few_clusters(n_clusters: int, confidence: float = 0.95) -> bool:
    """Whether an interval resampled over ``n_clusters`` clusters is too coarse for a verdict at
    ``confidence``: a percentile interval excludes 0 whenever every cluster moves the same way,
    which under no difference happens by chance with probability ``0.5**n`` on each side; above
    the interval's own one-sided level ``(1 - confidence) / 2`` the interval cannot be trusted to
    exclude 0 for a reason (5 clusters: 0.031 > 0.025; 6 clusters: 0.016)."""
    return n_clusters < 1 or 0.5**n_clusters > (1 - confidence) / 2


def _verdict(
    row: PairedResult, n_clusters: int | None = None, confidence: float = 0.95, n_clusters_errors: int | None = None
) -> str:
    """``n_clusters``: what the failure-rate interval resampled (the pairs both attempted);
    ``n_clusters_errors``: what the median-difference interval resampled (the pairs both
    estimated, default the same). Each interval speaks only with enough clusters of its own."""
    if n_clusters is not None and too_few_clusters(n_clusters, confidence):
        # the cluster-level analogue of "cannot reach alpha" for the signed-rank test
        unit = row.ci_clusters.split(" ", 1)[-1] if row.ci_clusters else "clusters"
        return f"no verdict: {n_clusters} {unit} are too few for a {confidence:.0%} interval"
    if n_clusters_errors is None:
        n_clusters_errors = n_clusters
    said = []
    if row.fail_diff_hi is not None and row.fail_diff_hi < 0:
        said.append("fewer failures")
    elif row.fail_diff_lo is not None and row.fail_diff_lo > 0:
        said.append("more failures")
    # the median difference is over the pairs both estimated: a method that answers 3 of 100
    # pairs must not be said to have "smaller errors" from those 3
    if n_clusters_errors is None or not too_few_clusters(n_clusters_errors, confidence):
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
        for k, (group, sub) in enumerate(groups):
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
            # by position: a condition called "all" is a group of its own family
            row.family = f"{dataset}: all pairs" if k == 0 else f"{dataset}: by {by}"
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
            n_clusters_errors = int(both.sum()) if labels is None else len(pd.unique(labels[both]))
            row.ci_clusters = f"{n_clusters} {name.split(' ')[0]}"
            row.verdict = _verdict(row, n_clusters, confidence, n_clusters_errors)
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
