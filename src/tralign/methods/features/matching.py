"""Matching two images' descriptors (step 3 of the pipeline in ``tralign.methods.features``)."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from tralign.methods.features.config import FeatureConfig
from tralign.methods.features.keypoints import Features


def match_features(cfg: FeatureConfig, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_map, i_live)`` of the accepted matches.

    Equal, index for index, to OpenCV's brute-force matcher run forward (2-NN and the ratio
    test, ties to the lower index) and backward (cross-check), but from one distance matrix
    per pair instead of two full passes: a GEMM that is exact for the descriptors of
    :func:`_exact_distances` (see there). Other descriptors take OpenCV's two passes.
    """
    empty = (np.zeros(0, int), np.zeros(0, int))
    if len(map_feats) == 0 or len(live_feats) == 0:
        return empty
    a, b = map_feats.descriptors, live_feats.descriptors
    exact = _exact_distances(a, b, map_feats.binary)
    if exact is None:
        return _match_features_opencv(cfg, map_feats, live_feats)
    dist, to_distance = exact
    rows = np.arange(len(a))
    best = np.argmin(dist, axis=1)  # first index among equal distances, as BFMatcher
    keep = np.ones(len(a), bool)
    if cfg.ratio is not None and len(b) > 1:
        best_value = dist[rows, best]
        dist[rows, best] = np.inf  # the second neighbour is the row's minimum without the best
        second = to_distance(dist.min(axis=1))
        dist[rows, best] = best_value  # restore for the backward pass
        keep = to_distance(best_value) < cfg.ratio * second  # ties fail with ratio 1.0, as in the two-pass matcher
    i_map, i_live = rows[keep], best[keep]
    if cfg.cross_check and len(i_map):
        # Backward best match of each live descriptor, without argmin along axis 0 (a strided
        # scan, far slower than a min: docs/speed.md): i is j's match when it attains the column minimum
        # and, as BFMatcher keeps the lowest index among equals, no lower i' attains it too.
        is_min = dist == dist.min(axis=0)
        mutual = is_min[i_map, i_live]
        tied = np.flatnonzero(np.count_nonzero(is_min, axis=0) > 1)
        if len(tied):
            first = np.full(len(b), -1)
            first[tied] = np.argmax(is_min[:, tied], axis=0)
            in_tie = mutual & (first[i_live] >= 0)
            mutual[in_tie] = first[i_live[in_tie]] == i_map[in_tie]
        i_map, i_live = i_map[mutual], i_live[mutual]
    return i_map.astype(int), i_live.astype(int)


# float32 holds every integer below 2**24 exactly; a GEMM whose every product and partial
# sum is such an integer is therefore exact, in whatever order the BLAS adds.
_FLOAT32_EXACT = 2.0**24


def _exact_distances(a: np.ndarray, b: np.ndarray, binary: bool) -> tuple[np.ndarray, Any] | None:
    """``(matrix, to_distance)``: a map-to-live matrix that orders every row and column as
    ``cv2.BFMatcher``'s distances do, ties included, and the map from its values to those
    distances (as float64); None when no such exact matrix is available.

    Binary descriptors: with bits as +-1, ``x.(-y) = 2 hamming - bits``, an exact integer
    GEMM, increasing in the Hamming distance. Float descriptors qualify when they are
    integer-valued and small enough that squared distances stay below 2**24 (SIFT's are:
    OpenCV rounds them to 0..255); the matrix is then ``float32(sqrt(d^2))`` with ``d^2``
    exact, which is what OpenCV computes too. Rounding the square root can make distinct
    ``d^2`` equal, so ties are decided on this matrix, not on ``d^2``.
    """
    if binary:
        if a.dtype != np.uint8 or b.dtype != np.uint8 or a.shape[1] != b.shape[1]:
            return None
        n_bits = 8 * a.shape[1]
        signs_a = np.unpackbits(a, axis=1).astype(np.float32) * 2 - 1
        neg_signs_b = 1 - np.unpackbits(b, axis=1).astype(np.float32) * 2
        return signs_a @ neg_signs_b.T, lambda m: (np.asarray(m, np.float64) + n_bits) / 2
    if a.dtype != np.float32 or b.dtype != np.float32 or a.shape[1] != b.shape[1]:
        return None
    if not (_is_integral(a) and _is_integral(b)):
        return None
    dim = a.shape[1]
    peak = max(float(np.abs(a).max()), float(np.abs(b).max()))
    span = max(float(a.max()), float(b.max())) - min(float(a.min()), float(b.min()))
    # Largest intermediates: 2 x.y (and |x|^2 + |y|^2) below 2 dim peak^2, d^2 below dim span^2.
    if max(2 * dim * peak**2, dim * span**2) >= _FLOAT32_EXACT:
        return None
    sq = a @ b.T
    sq *= -2
    sq += np.einsum("ij,ij->i", a, a)[:, None]
    sq += np.einsum("ij,ij->i", b, b)[None, :]
    np.maximum(sq, 0, out=sq)
    return np.sqrt(sq, out=sq), lambda m: np.asarray(m, np.float64)


def _is_integral(x: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(x))) and bool(np.array_equal(x, np.round(x)))


def _match_features_opencv(cfg: FeatureConfig, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
    """The two-pass brute-force matching, for descriptors without an exact distance matrix."""
    norm = cv2.NORM_HAMMING if map_feats.binary else cv2.NORM_L2
    matcher = cv2.BFMatcher(norm)
    a, b = map_feats.descriptors, live_feats.descriptors
    k = 2 if cfg.ratio is not None and len(b) > 1 else 1
    forward = matcher.knnMatch(a, b, k=k)
    i_map, i_live = [], []
    for candidates in forward:
        if not candidates:
            continue
        best = candidates[0]
        if k == 2 and len(candidates) > 1 and not best.distance < cfg.ratio * candidates[1].distance:
            continue
        i_map.append(best.queryIdx)
        i_live.append(best.trainIdx)
    i_map_arr, i_live_arr = np.array(i_map, int), np.array(i_live, int)
    if cfg.cross_check and len(i_map_arr):
        backward = matcher.match(b, a)
        back = np.full(len(b), -1, int)
        for m in backward:
            back[m.queryIdx] = m.trainIdx
        mutual = back[i_live_arr] == i_map_arr
        i_map_arr, i_live_arr = i_map_arr[mutual], i_live_arr[mutual]
    return i_map_arr, i_live_arr
