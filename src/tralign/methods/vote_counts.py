"""Vote counts of a histogram at every sub-bin offset at once, equal to ``np.histogram``'s.

GRIEF's vote and ``fuse`` count the same displacements into 20 shifted copies of one
histogram; 20 calls of ``np.histogram`` per vote were ~2 ms of a frame. Here all edges of all
offsets are sorted once, one ``searchsorted`` places every vote among them, and a per-offset
cumulative count turns that place into the vote's bin in every offset: ``#{edges of offset k
<= x}``, which is what ``np.histogram`` (edges given as an array) computes by ``searchsorted``
too, the last bin closed. Integer counts, so the result is the same array exactly
(``tests/test_vote_counts.py``).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


class OffsetHistogram:
    """Counts of values into each row of ``edges`` (``(n_offsets, n_bins + 1)``, each row increasing)."""

    def __init__(self, edges: np.ndarray):
        edges = np.asarray(edges, dtype=np.float64)
        if edges.ndim != 2 or edges.shape[1] < 2 or np.any(np.diff(edges, axis=1) <= 0):
            raise ValueError("edges must be rows of increasing bin edges")
        self.n_offsets, self.n_bins = edges.shape[0], edges.shape[1] - 1
        self.last = edges[:, -1]
        flat = edges.ravel()
        order = np.argsort(flat, kind="stable")
        self.sorted_edges = flat[order]
        owner = np.repeat(np.arange(self.n_offsets), edges.shape[1])[order]
        # below[k, p]: how many of offset k's edges are among the p smallest edges overall
        below = np.zeros((self.n_offsets, len(flat) + 1), np.int64)
        below[owner, np.arange(1, len(flat) + 1)] = 1
        self.below = np.cumsum(below, axis=1)

    def counts(self, values: np.ndarray) -> np.ndarray:
        """``(n_offsets, n_bins)`` int64: row k is ``np.histogram(values, edges[k])[0]``."""
        values = np.asarray(values, dtype=np.float64).ravel()
        place = np.searchsorted(self.sorted_edges, values, side="right")
        index = self.below[:, place] - 1  # the bin of each value in each offset (-1: below the first edge)
        closed = values[None, :] == self.last[:, None]  # np.histogram's last bin holds its right edge
        index[closed] = self.n_bins - 1
        valid = (index >= 0) & (index < self.n_bins) & ~np.isnan(values)[None, :]
        flat = (index + self.n_bins * np.arange(self.n_offsets)[:, None])[valid]
        return np.bincount(flat, minlength=self.n_offsets * self.n_bins).reshape(self.n_offsets, self.n_bins)


@lru_cache(maxsize=32)
def vote_offsets(bin_width: float, vote_range: float, n_offsets: int) -> tuple[np.ndarray, OffsetHistogram]:
    """``vote_histogram``'s edges at each offset (computed as it computes them) and their counter."""
    n_bins = int(np.ceil(2 * vote_range / bin_width))
    edges = np.stack([(-vote_range + k * bin_width / n_offsets) + bin_width * np.arange(n_bins + 1) for k in range(n_offsets)])
    edges.setflags(write=False)
    return edges, OffsetHistogram(edges)
