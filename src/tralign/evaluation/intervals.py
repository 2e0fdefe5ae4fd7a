"""Bootstrap confidence intervals that respect how the pairs of a data set hang together.

Pairs are often not independent: on GRIEF's all-pairs protocol every image takes part in 11
pairs and every place in 66, so an unlucky place moves dozens of pairs at once. Resampling
pairs as if they were independent then gives intervals that are too narrow. The *cluster
bootstrap* resamples whole clusters (places, or traversals) with replacement and keeps every
pair of a drawn cluster; with one pair per cluster it is the ordinary bootstrap.

Every interval here is :func:`scipy.stats.bootstrap` (BCa by default, seeded) over the
cluster indices, with a vectorised statistic: a resample is a vector of cluster counts, and
the statistic is a weighted mean or weighted median of the values with those counts. BCa
falls back to the percentile interval where its jackknife is degenerate (few clusters).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd

Statistic = Literal["mean", "median"]
#: columns that may name the clusters of a data set; "auto" picks ``position`` (the place)
CLUSTER_COLUMNS = ("position", "sequence", "condition")
DEFAULT_RESAMPLES = 999
DEFAULT_CONFIDENCE = 0.95
DEFAULT_SEED = 0
#: memory cap for one batch of resamples (values x resamples)
_BATCH_CELLS = 2_000_000
#: sorted values per block in the weighted median (see ``bootstrap_interval``)
_BLOCK = 32
#: above this many clusters the percentile interval is used instead of BCa (see below)
BCA_MAX_CLUSTERS = 1000


@dataclass(frozen=True)
class Interval:
    low: float | None
    high: float | None
    method: str  # "BCa", "percentile", or why there is none

    def excludes(self, value: float = 0.0) -> bool:
        return self.low is not None and self.high is not None and (self.high < value or self.low > value)


def bootstrap_interval(
    values: np.ndarray,
    statistic: Statistic = "mean",
    clusters: np.ndarray | None = None,
    confidence: float = DEFAULT_CONFIDENCE,
    n_resamples: int = DEFAULT_RESAMPLES,
    seed: int = DEFAULT_SEED,
    method: str = "BCa",
) -> Interval:
    """Interval for the mean or median of ``values``, resampling ``clusters`` (default: each value alone).

    A failure rate is the mean of 0/1 failure flags; a paired difference is the statistic of
    per-pair differences. Fewer than two clusters give no interval; constant values give a
    zero-width one (the bootstrap cannot vary them).
    """
    x = np.asarray(values, dtype=np.float64)
    keep = ~np.isnan(x)
    x = x[keep]
    if clusters is None:
        groups = np.arange(len(x))
    else:
        groups = np.unique(np.asarray(clusters, dtype=object)[keep].astype(str), return_inverse=True)[1].reshape(-1)
    x, groups = _canonical(x, groups)
    n_clusters = int(groups.max()) + 1 if len(groups) else 0
    if n_clusters < 2:
        return Interval(None, None, f"{n_clusters} cluster(s): no interval")
    if np.ptp(x) == 0:
        return Interval(float(x[0]), float(x[0]), "constant values")
    order = np.argsort(x, kind="stable")
    xs, cs = x[order], groups[order]
    sums = np.bincount(groups, weights=x, minlength=n_clusters)
    sizes = np.bincount(groups, minlength=n_clusters).astype(np.float64)
    # a row's weights add up to at most (clusters drawn) x (largest cluster): the narrowest exact integer type
    bound = n_clusters * sizes.max()
    weight_type = np.int16 if bound < 2**15 else np.int32 if bound < 2**31 else np.int64
    # the sorted values in blocks of _BLOCK, the last one padded with a cluster of weight 0
    n_blocks = -(-len(xs) // _BLOCK)
    padded = np.concatenate([cs, np.full(n_blocks * _BLOCK - len(xs), n_clusters)])

    def kth(weights: np.ndarray, block_end: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Index (into the sorted values) of the k-th smallest value of each row's multiset."""
        rows = np.arange(len(k))
        block = (block_end < k[:, None]).sum(axis=1)  # the first block whose running weight reaches k
        before = np.where(block > 0, block_end[rows, np.maximum(block - 1, 0)], 0)
        inside = np.cumsum(weights[rows, block], axis=1, dtype=weight_type)
        index: np.ndarray = block * _BLOCK + (inside < (k - before)[:, None]).sum(axis=1)
        return index

    def weighted(idx: np.ndarray, axis: int = -1) -> np.ndarray:
        idx = np.moveaxis(np.asarray(idx), axis, -1)
        flat = idx.reshape(-1, idx.shape[-1])
        rows = flat.shape[0]
        counts = np.bincount((flat + n_clusters * np.arange(rows)[:, None]).ravel(), minlength=rows * n_clusters)
        counts = counts.reshape(rows, n_clusters)
        if statistic == "mean":
            counts = counts.astype(np.float64)
            out = (counts @ sums) / (counts @ sizes)
        else:
            # each sorted value weighs its cluster's count in the resample; the k-th smallest of
            # the resampled multiset is the first sorted value whose running weight reaches k.
            # Exact integers throughout; the running weight is summed by block first, so only
            # the block holding the k-th value is summed value by value.
            with_zero = np.zeros((rows, n_clusters + 1), weight_type)
            with_zero[:, :n_clusters] = counts
            weights = with_zero[:, padded].reshape(rows, n_blocks, _BLOCK)
            block_end = np.cumsum(weights.sum(axis=2, dtype=weight_type), axis=1, dtype=weight_type)
            total = block_end[:, -1]
            lo, hi = kth(weights, block_end, (total + 1) // 2), kth(weights, block_end, total // 2 + 1)
            out = (xs[lo] + xs[hi]) / 2
        return out.reshape(idx.shape[:-1])

    batch = max(1, _BATCH_CELLS // max(len(x), 1))
    # what scipy resamples: the cluster numbers, in a small type where they fit (its copies of
    # them, resamples x clusters, are then a quarter of the memory)
    cluster_ids = np.arange(n_clusters, dtype=np.int16 if n_clusters <= 2**15 else np.intp)
    if method == "BCa" and n_clusters > BCA_MAX_CLUSTERS:
        # BCa's jackknife costs clusters^2; with this many clusters its correction is negligible
        method = "percentile"
    for how in dict.fromkeys([method, "percentile"]):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a degenerate BCa warns and returns NaN: handled below
            res = _scipy_bootstrap(cluster_ids, weighted, n_resamples, batch, confidence, how, seed)
        low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
        if np.isfinite(low) and np.isfinite(high):
            return Interval(low, high, how)
    return Interval(None, None, "bootstrap degenerate")


def _canonical(x: np.ndarray, groups: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The values and cluster numbers in an order that does not depend on the order of the rows.

    A seeded bootstrap draws cluster *numbers*: numbered by first appearance, the same results
    written in another order gave another interval. Clusters are numbered by (sum, size, label
    order) and rows sorted by (cluster, value), so one value per cluster is numbered exactly as
    ``clusters=None`` numbers them (the ordinary bootstrap of the sorted values)."""
    if len(x) == 0:
        return x, groups
    rows = np.lexsort((x, groups))
    x, groups = x[rows], groups[rows]
    n = int(groups.max()) + 1
    sums = np.bincount(groups, weights=x, minlength=n)
    sizes = np.bincount(groups, minlength=n)
    rank = np.empty(n, dtype=np.intp)
    rank[np.lexsort((np.arange(n), sizes, sums))] = np.arange(n)
    groups = rank[groups]
    rows = np.lexsort((x, groups))
    return x[rows], groups[rows]


def _scipy_bootstrap(
    data: np.ndarray,
    statistic: Callable[..., np.ndarray],
    n_resamples: int,
    batch: int,
    confidence: float,
    method: str,
    seed: int,
) -> Any:
    from scipy import stats as sps  # slow to import: only when intervals are asked for

    return sps.bootstrap(
        (data,),
        statistic,
        n_resamples=n_resamples,
        batch=batch,
        vectorized=True,
        axis=-1,
        confidence_level=confidence,
        method=method,
        rng=np.random.default_rng(seed),
    )


def cluster_labels(frame: pd.DataFrame, cluster: str | None = "auto") -> tuple[np.ndarray | None, str]:
    """Cluster label per row and its plain-words name.

    ``auto``: the place (``position``) where the rows give one, else none (independent
    pairs). ``none``: independent pairs. Otherwise a column of ``CLUSTER_COLUMNS``. Labels
    include the data set, so places of two data sets never merge.
    """
    if cluster in (None, "none", "pair"):
        return None, "pairs (independent)"
    if cluster == "auto":
        has_place = "position" in frame and frame["position"].notna().all() and len(frame) > 0
        if not has_place:
            return None, "pairs (independent; no places known)"
        cluster = "position"
    if cluster not in CLUSTER_COLUMNS:
        from tralign.errors import ConfigError

        raise ConfigError(f"cannot cluster by {cluster!r}; use auto, none or one of {', '.join(CLUSTER_COLUMNS)}")
    labels = frame["dataset"].astype(str) + "\x1f" + frame[cluster].astype(str)
    name = {"position": "places", "sequence": "traversals", "condition": "conditions"}[cluster]
    return labels.to_numpy(), name
