"""Statistics the thesis judges methods by (§5.3–5.5), beyond the summary of ``metrics``.

All errors are absolute errors ``e = |estimate - gt|`` in px, where estimates and ground
truth are shifts ``x_live - x_map`` (tralign's sign convention). A pair with no estimate is a
*failure*: it counts against every failure rate and threshold curve, but has no error, so it
is left out of moments and of paired tests (which then report how many such pairs there were).

One module per job, every name importable from here:

* :mod:`~tralign.evaluation.stats.errors`: :func:`scored`, :func:`errors_of`, :func:`failures`:
  which pairs count, their errors and their failures;
* :mod:`~tralign.evaluation.stats.shape`: :func:`moments` / :func:`normality` (skewness and
  excess kurtosis with population moments, the thesis's formulas, and a plain-words verdict
  by its rule of thumb), :func:`distribution_table`, :func:`thesis_table`;
* :mod:`~tralign.evaluation.stats.paired`: :func:`paired_test`, :func:`compare_methods`
  (Wilcoxon signed-rank on the pairs both methods estimated, Holm per family, bootstrap
  intervals of the paired differences), :func:`select_best`, :func:`adjust_families`;
* :mod:`~tralign.evaluation.stats.curves`: :func:`threshold_curve` (share of pairs with
  ``e <= t`` for ``t = 0..200`` px), :func:`run_lengths` (per traversal, the longest run of
  consecutive failures), :func:`sequence_kpis`.

``scipy.stats`` is imported on first use only (see :func:`~tralign.evaluation.stats.shape.scipy_stats`).
"""

from __future__ import annotations

from tralign.evaluation.metrics import iter_groups  # the figures group pairs as the tests here do
from tralign.evaluation.stats.curves import DEFAULT_THRESHOLDS, longest_run, run_lengths, sequence_kpis, threshold_curve
from tralign.evaluation.stats.errors import errors_of, failures, scored
from tralign.evaluation.stats.paired import (
    ALTERNATIVES,
    PairedResult,
    adjust_families,
    compare_methods,
    compare_pair,
    holm,
    min_p_value,
    paired_frame,
    paired_test,
    rank_biserial,
    select_best,
    too_few_clusters,
)
from tralign.evaluation.stats.shape import (
    KURTOSIS_NORMAL,
    SKEW_HIGH,
    SKEW_SYMMETRIC,
    Normality,
    distribution_table,
    moments,
    normality,
    thesis_table,
)

__all__ = [
    "ALTERNATIVES",
    "DEFAULT_THRESHOLDS",
    "KURTOSIS_NORMAL",
    "SKEW_HIGH",
    "SKEW_SYMMETRIC",
    "Normality",
    "PairedResult",
    "adjust_families",
    "compare_methods",
    "compare_pair",
    "distribution_table",
    "errors_of",
    "failures",
    "holm",
    "iter_groups",
    "longest_run",
    "min_p_value",
    "moments",
    "normality",
    "paired_frame",
    "paired_test",
    "rank_biserial",
    "run_lengths",
    "scored",
    "select_best",
    "sequence_kpis",
    "thesis_table",
    "threshold_curve",
    "too_few_clusters",
]
