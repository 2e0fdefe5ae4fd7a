"""Peaks of evidence over shift, shared by the methods and the evaluation: the histogram vote
of the feature aligners, the peak of a similarity curve (Siamese nets, NCC; thesis §5.2.1,
Figure 9), and how distinct a peak is (the confidence most methods report).

Every shift is ``x_live - x_map`` in pixels.

Vote: displacements ``dx`` go into ``bin_width``-px bins over ``[-vote_range, vote_range]``,
tried at ``n_offsets`` sub-bin offsets; the fullest bin wins (:func:`vote_histogram`).

Curve: ``(shifts, similarity)`` with evenly spaced shifts. Transforms: ``none``; ``spline``
(cubic spline through the samples, evaluated on a 1-px grid); ``gauss`` (Gaussian blur,
removes sudden changes); ``tophat`` (white top-hat: the curve minus its morphological
opening, which removes a slowly varying background so a narrow true peak beats a broad
hump); ``tophat-gauss`` (top-hat, then blur). Thesis Algorithm 2 takes ``argmax``; with
``subpixel`` a parabola through the maximum and its two neighbours refines it.

Distinctness: ``1 - (best evidence farther than 35 px + prior) / (peak evidence + prior)``
(:func:`peak_distinctness`); 35 px is the failure threshold, fixed a priori.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

from tralign.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

#: a competing peak counts as "elsewhere" beyond this many px: the failure threshold, fixed a priori
FAR_RADIUS = 35.0


def peak_distinctness(xs: np.ndarray, ys: np.ndarray, peak_x: float, radius: float = FAR_RADIUS, prior: float = 0.0) -> float:
    """``1 - (best evidence farther than radius from peak_x + prior) / (peak evidence + prior)``.

    Evidence is ``ys`` minus its median, clipped at 0, so a curve's flat background counts
    as nothing. ``prior`` (a pseudo-count, for vote histograms) keeps a winner of one or two
    votes from looking certain. 0 when there is no positive evidence near the peak.
    """
    import numpy as np

    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    if len(ys) == 0:
        return 0.0
    evidence = np.clip(ys - np.median(ys), 0.0, None)
    near = np.abs(xs - peak_x) <= radius
    top = float(evidence[near].max()) if near.any() else 0.0
    if top <= 0:
        return 0.0
    far = float(evidence[~near].max()) if (~near).any() else 0.0
    return float(np.clip(1.0 - (far + prior) / (top + prior), 0.0, 1.0))


# --- vote counts at every sub-bin offset at once ---------------------------------------------
# GRIEF's vote and ``fuse`` count the same displacements into 20 shifted copies of one histogram;
# 20 calls of ``np.histogram`` per vote were ~2 ms of a frame. All edges of all offsets are sorted
# once, one ``searchsorted`` places every vote among them, and a per-offset cumulative count turns
# that place into the vote's bin in every offset: ``#{edges of offset k <= x}``, which is what
# ``np.histogram`` (edges given as an array) computes by ``searchsorted`` too, the last bin closed.
# Integer counts, so the result is the same array exactly (tests/test_peaks.py).


class OffsetHistogram:
    """Counts of values into each row of ``edges`` (``(n_offsets, n_bins + 1)``, each row increasing)."""

    def __init__(self, edges: np.ndarray):
        import numpy as np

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
        import numpy as np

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
    import numpy as np

    n_bins = int(np.ceil(2 * vote_range / bin_width))
    edges = np.stack([(-vote_range + k * bin_width / n_offsets) + bin_width * np.arange(n_bins + 1) for k in range(n_offsets)])
    edges.setflags(write=False)
    return edges, OffsetHistogram(edges)


@dataclass
class Vote:
    shift: float | None
    inliers: np.ndarray  # boolean mask over the voted displacements
    edges: np.ndarray
    counts: np.ndarray


def vote_histogram(
    dx: np.ndarray,
    bin_width: float,
    vote_range: float,
    n_offsets: int = 1,
    inlier_radius: float | None = None,
    weights: np.ndarray | None = None,
) -> Vote:
    """Histogram voting on horizontal displacements ``dx`` (``x_live - x_map``).

    The histogram spans ``[-vote_range, vote_range]`` in ``bin_width`` bins; with
    ``n_offsets > 1`` it is rebuilt with its edges moved by ``bin_width / n_offsets`` each
    time, and the fullest bin over all offsets wins (the first one on ties). The estimate
    is the mean of the winning bin's votes or, with ``inlier_radius``, of the votes within
    that radius of the bin centre (no estimate, ``shift`` None, when none is that close). Votes
    outside the range are ignored.

    ``weights`` (optional, one per vote, >= 0) make each vote count by its weight in the
    histogram and in the mean; votes of weight 0 are not inliers. Without weights the
    result is exactly the unweighted vote.
    """
    import numpy as np

    dx = np.asarray(dx, dtype=np.float64)
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != dx.shape:
            raise ConfigError(f"vote weights have shape {weights.shape}, votes {dx.shape}")
    n_bins = int(np.ceil(2 * vote_range / bin_width))
    best_count, best_edges, best_counts, best_bin = -1, None, None, 0
    if weights is None:  # every offset's counts at once, the same integers (OffsetHistogram)
        all_edges, counter = vote_offsets(float(bin_width), float(vote_range), int(n_offsets))
        all_counts = counter.counts(dx)
    for k in range(n_offsets):
        if weights is None:
            edges, counts = all_edges[k], all_counts[k]
        else:
            start = -vote_range + k * bin_width / n_offsets
            edges = start + bin_width * np.arange(n_bins + 1)
            counts, _ = np.histogram(dx, edges, weights=weights)
        i = int(np.argmax(counts)) if len(counts) else 0
        if counts[i] > best_count:
            best_count, best_edges, best_counts, best_bin = counts[i] if weights is not None else int(counts[i]), edges, counts, i
    assert best_edges is not None and best_counts is not None
    if best_count <= 0:
        return Vote(None, np.zeros(len(dx), bool), best_edges, best_counts)
    lo, hi = best_edges[best_bin], best_edges[best_bin + 1]
    if inlier_radius is None:
        inliers = (dx >= lo) & (dx < hi)
        if best_bin == len(best_counts) - 1:  # np.histogram's last bin is closed: it counted dx == hi
            inliers |= dx == hi
    else:
        inliers = np.abs(dx - (lo + hi) / 2) <= inlier_radius
    if weights is not None:
        inliers &= weights > 0
    if not inliers.any():  # an inlier_radius under half a bin can hold none of the bin's votes: the mean was nan
        return Vote(None, inliers, best_edges, best_counts)
    if weights is not None:
        return Vote(float(np.average(dx[inliers], weights=weights[inliers])), inliers, best_edges, best_counts)
    return Vote(float(dx[inliers].mean()), inliers, best_edges, best_counts)


def vote_confidence(vote: Vote) -> float:
    """Distinctness of the winning bin against the fullest bin far from it (``FeatureAligner``'s confidence)."""
    assert vote.shift is not None
    centres = (vote.edges[:-1] + vote.edges[1:]) / 2
    return peak_distinctness(centres, vote.counts, vote.shift, prior=1.0)


PEAK_TRANSFORMS = ("none", "spline", "gauss", "tophat", "tophat-gauss")


def transform_curve(
    shifts: np.ndarray, sim: np.ndarray, transform: str = "none", sigma: float = 2.0, tophat_size: int = 15
) -> tuple[np.ndarray, np.ndarray]:
    """The transformed curve; ``sigma`` and ``tophat_size`` are in curve samples."""
    import numpy as np
    from scipy import interpolate, ndimage  # on use: a vote needs none of scipy

    shifts = np.asarray(shifts, dtype=np.float64)
    sim = np.asarray(sim, dtype=np.float64)
    if transform not in PEAK_TRANSFORMS:
        raise ConfigError(f"unknown peak transform {transform!r}; known: {', '.join(PEAK_TRANSFORMS)}")
    if transform == "none" or len(sim) < 4:
        return shifts, sim
    if transform == "spline":
        fine = np.arange(shifts[0], shifts[-1] + 1e-9, 1.0)
        return fine, interpolate.CubicSpline(shifts, sim)(fine)
    out = sim
    if transform.startswith("tophat"):
        out = ndimage.white_tophat(out, size=max(3, int(tophat_size)), mode="nearest")
    if transform.endswith("gauss"):
        out = ndimage.gaussian_filter1d(out, sigma, mode="nearest")
    return shifts, out


def peak(shifts: np.ndarray, values: np.ndarray, subpixel: bool = True) -> tuple[float, float]:
    """``(shift, value)`` at the curve's maximum, parabola-refined between samples."""
    import numpy as np

    i = int(np.argmax(values))
    best = float(shifts[i])
    if subpixel and 0 < i < len(values) - 1:
        left, mid, right = values[i - 1], values[i], values[i + 1]
        denom = left - 2 * mid + right
        if denom < 0:
            offset = 0.5 * (left - right) / denom  # in samples, within (-0.5, 0.5)
            best += float(offset) * float(shifts[i + 1] - shifts[i])
    return best, float(values[i])


def find_peak(
    shifts: np.ndarray, sim: np.ndarray, transform: str = "none", subpixel: bool = True, sigma: float = 2.0, tophat_size: int = 15
) -> tuple[float, float]:
    xs, ys = transform_curve(shifts, sim, transform, sigma=sigma, tophat_size=tophat_size)
    return transformed_peak(xs, ys, transform, subpixel)


def transformed_peak(xs: np.ndarray, ys: np.ndarray, transform: str, subpixel: bool = True) -> tuple[float, float]:
    """:func:`peak` of a curve already transformed by ``transform`` (:func:`transform_curve`)."""
    # the spline is already on a 1-px grid: a parabola would only add noise
    return peak(xs, ys, subpixel=subpixel and transform != "spline")
