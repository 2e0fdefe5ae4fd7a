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
    :func:`_exact_distances` (see there). Other float descriptors take a GEMM whose uncertain
    decisions OpenCV redoes (:func:`match_float_descriptors`); the rest OpenCV's two passes.
    """
    empty = (np.zeros(0, int), np.zeros(0, int))
    if len(map_feats) == 0 or len(live_feats) == 0:
        return empty
    a, b = map_feats.descriptors, live_feats.descriptors
    exact = _exact_distances(a, b, map_feats.binary)
    if exact is None:
        if not map_feats.binary:  # non-integer floats (XFeat, KAZE, SURF): one GEMM, unsure rows and columns by OpenCV
            matched = match_float_descriptors(a, b, cfg.ratio, cfg.cross_check)
            if matched is not None:
                return matched
        return _match_features_opencv(cfg, map_feats, live_feats)
    dist, to_distance = exact
    rows = np.arange(len(a))
    best = np.argmin(dist, axis=1)  # first index among equal distances, as BFMatcher
    keep = np.ones(len(a), bool)
    if cfg.ratio is not None and len(b) > 1:
        best_value = dist[rows, best]
        dist[rows, best] = _above_all(dist)  # the second neighbour is the row's minimum without the best
        second = to_distance(dist.min(axis=1))
        dist[rows, best] = best_value  # restore for the backward pass
        keep = to_distance(best_value) < cfg.ratio * second  # ties fail with ratio 1.0, as in the two-pass matcher
    i_map, i_live = rows[keep], best[keep]
    if cfg.cross_check and len(i_map):
        mutual = mutual_exact(dist, i_map, i_live)  # the backward best match, lowest index on ties
        i_map, i_live = i_map[mutual], i_live[mutual]
    return i_map.astype(int), i_live.astype(int)


# float32 holds every integer below 2**24 exactly; a GEMM whose every product and partial
# sum is such an integer is therefore exact, in whatever order the BLAS adds.
_FLOAT32_EXACT = 2.0**24


def _exact_distances(a: np.ndarray, b: np.ndarray, binary: bool) -> tuple[np.ndarray, Any] | None:
    """``(matrix, to_distance)``: a map-to-live matrix that orders every row and column as
    ``cv2.BFMatcher``'s distances do, ties included, and the map from its values to those
    distances (as float64); None when no such exact matrix is available.

    Binary descriptors: the Hamming distances themselves, by faiss's popcount kernel
    (:func:`_hamming_matrix`, ~3x faster than the GEMM); without it, with bits as +-1,
    ``x.(-y) = 2 hamming - bits``, an exact integer GEMM, increasing in the Hamming distance
    (the same order, ties included). Float descriptors qualify when they are
    integer-valued and small enough that squared distances stay below 2**24 (SIFT's are:
    OpenCV rounds them to 0..255); the matrix is then ``float32(sqrt(d^2))`` with ``d^2``
    exact, which is what OpenCV computes too. Rounding the square root can make distinct
    ``d^2`` equal, so ties are decided on this matrix, not on ``d^2``.
    """
    if binary:
        if a.dtype != np.uint8 or b.dtype != np.uint8 or a.shape[1] != b.shape[1]:
            return None
        hamming = _hamming_matrix(a, b)
        if hamming is not None:
            return hamming, lambda m: np.asarray(m, np.float64)
        n_bits = 8 * a.shape[1]
        return _bit_signs(a, 2) @ _bit_signs(b, -2).T, lambda m: (np.asarray(m, np.float64) + n_bits) / 2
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


def _hamming_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """The ``len(a) x len(b)`` Hamming distances of packed binary codes as uint16 (at most 8 x bytes,
    exact), computed by ``faiss.hammings`` on one thread; None when faiss is not installed or the
    codes are not whole 64-bit words (AKAZE's 61 bytes), which the GEMM then takes."""
    if a.shape[1] % 8 or len(a) * len(b) == 0:
        return None
    try:
        import faiss
    except ImportError:
        return None
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    out = np.empty((len(a), len(b)), np.int32)
    faiss.hammings(faiss.swig_ptr(a), faiss.swig_ptr(b), len(a), len(b), a.shape[1], faiss.swig_ptr(out))
    # uint16 holds every distance of codes up to 8,191 bytes, and its reductions are ~2x faster than int32's
    return out.astype(np.uint16) if a.shape[1] < 8192 else out


def _above_all(dist: np.ndarray) -> float | int:
    """A value above every distance of ``dist``: masks an entry out of a minimum."""
    return np.inf if dist.dtype.kind == "f" else int(np.iinfo(dist.dtype).max)


def _bit_signs(x: np.ndarray, scale: int) -> np.ndarray:
    """The bits of ``x`` as float32 ``scale * bit - scale / 2``: +-1 (bit 1 -> +1 for ``scale=2``, -1 for
    ``-2``), computed in place (the two temporaries of ``bits * 2 - 1`` took ~1 ms of a 1,600-feature pair)."""
    signs = np.unpackbits(x, axis=1).astype(np.float32)
    signs *= scale
    signs -= scale / 2
    return signs


def _is_integral(x: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(x))) and bool(np.array_equal(x, np.round(x)))


# --- non-integer float descriptors: one GEMM, OpenCV where rounding could decide ---------------
# Brute-force L2 matching of non-integer float descriptors (XFeat, KAZE, SURF) from one GEMM,
# with exactly the matches of OpenCV's two passes (``cv2.BFMatcher(NORM_L2)``: forward 2-NN and
# the ratio test, backward cross-check, ties to the lower index).
#
# OpenCV's distance is ``float32(sqrt(q))`` with ``q`` the float32 sum of ``(a_k - b_k)^2``; a GEMM
# ``|a|^2 + |b|^2 - 2 a.b`` gives the same ``q`` only up to rounding, so its decisions are used only
# where rounding cannot change them. With ``E`` a bound on ``|GEMM value - q_opencv|`` for every
# entry (both roundings, Higham's ``gamma_n`` bound of a float32 sum of ``n`` terms in any order),
# a decision is certain when the values it compares are more than ``2 E`` apart, plus two ulps
# of the square root (distinct ``q`` can round to the same float32 distance, which is a tie for
# OpenCV). The rows (forward) and columns (backward) where some decision is not certain are
# matched again by OpenCV itself, so they are OpenCV's answers by construction; on XFeat's
# descriptors of real images that is a few rows per pair (``tests/test_features.py``).

_U = 2.0**-24  # float32 unit roundoff


def _gamma(n: int) -> float:
    return n * _U / (1 - n * _U)


def match_float_descriptors(
    a: np.ndarray, b: np.ndarray, ratio: float | None, cross_check: bool
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(i_map, i_live)`` as ``cv2.BFMatcher(NORM_L2)`` would match ``a`` to ``b``, or None
    when the descriptors are not finite float32 rows of one width (then use OpenCV's two passes)."""
    if a.dtype != np.float32 or b.dtype != np.float32 or a.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
        return None
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return None
    na, nb = np.einsum("ij,ij->i", a, a, dtype=np.float64), np.einsum("ij,ij->i", b, b, dtype=np.float64)
    big_a, big_b = float(np.sqrt(na.max())), float(np.sqrt(nb.max()))
    reach = (big_a + big_b) ** 2  # bounds every q and every sum of |terms| of a GEMM entry
    spread = (na.max() - na.min() + nb.max() - nb.min()) / 2
    dim = a.shape[1]
    if spread <= _gamma(dim) * reach:  # then it at most doubles the error bound
        # (nearly) equal norms, as XFeat's unit descriptors: q = offset - 2 a.b to within spread, a
        # GEMM of the descriptors themselves (the augmented one below is ~20 % slower)
        q = a @ (b * np.float32(-2)).T
        offset = float(na.max() + na.min() + nb.max() + nb.min()) / 2
        err = _gamma(dim) * 2 * big_a * big_b + spread
    else:
        # one GEMM gives q = |a|^2 + |b|^2 - 2 a.b: [a, |a|^2, 1] . [-2b, 1, |b|^2]
        a_aug = np.hstack([a, na.astype(np.float32)[:, None], np.ones((len(a), 1), np.float32)])
        b_aug = np.hstack([b * np.float32(-2), np.ones((len(b), 1), np.float32), nb.astype(np.float32)[:, None]])
        q, offset = a_aug @ b_aug.T, 0.0
        err = _gamma(dim + 2) * reach + _U * (big_a**2 + big_b**2)  # GEMM and rounded norms
    err += _gamma(dim + 2) * reach  # OpenCV's own float32 sum of squares
    tol = 2 * err + 4 * 2.0**-23 * reach  # two entries' errors, plus two ulps of the sqrt
    k = 2 if ratio is not None and len(b) > 1 else 1
    rows = np.arange(len(a))
    best = np.argmin(q, axis=1)
    first = q[rows, best].astype(np.float64)  # float64 from here: differences of float32 values are exact
    if len(b) > 1:
        q[rows, best] = np.inf
        second = q.min(axis=1).astype(np.float64) + offset
        q[rows, best] = first
    else:
        second = np.full(len(a), np.inf)
    first += offset
    unsure = second - first <= tol  # which neighbour is the best is not certain
    keep = np.ones(len(a), bool)
    if k == 2:
        assert ratio is not None
        keep, unsure_ratio = _ratio_decision(first, second, err, ratio)
        unsure = (unsure & keep) | unsure_ratio  # a certain rejection needs no index
    i_map, i_live = _exact_rows(a, b, rows[unsure], k, ratio, rows[keep & ~unsure], best[keep & ~unsure])
    if cross_check and len(i_map):
        i_map, i_live = _cross_check(a, b, q, tol, i_map, i_live)
    order = np.argsort(i_map, kind="stable")  # OpenCV's order: by map row
    return i_map[order].astype(int), i_live[order].astype(int)


def _ratio_decision(first: np.ndarray, second: np.ndarray, err: float, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """``(keep, unsure)`` of the test ``d1 < ratio * d2`` on distances known to within ``err`` in ``q``."""
    lo1, hi1 = np.sqrt(np.maximum(first - err, 0)) * (1 - _U), np.sqrt(first + err) * (1 + _U)
    lo2, hi2 = np.sqrt(np.maximum(second - err, 0)) * (1 - _U), np.sqrt(second + err) * (1 + _U)
    slack = 1 + 2.0**-50  # the double product ratio * d2
    keep = hi1 * slack < ratio * lo2
    reject = lo1 > ratio * hi2 * slack
    return keep, ~(keep | reject)


def _exact_rows(
    a: np.ndarray, b: np.ndarray, redo: np.ndarray, k: int, ratio: float | None, i_sure: np.ndarray, j_sure: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The sure forward matches plus OpenCV's own forward decisions for the rows in ``redo``."""
    if not len(redo):
        return i_sure, j_sure
    i_more, j_more = [], []
    for row, candidates in zip(redo, cv2.BFMatcher(cv2.NORM_L2).knnMatch(a[redo], b, k=k), strict=True):
        best = candidates[0]
        if k == 2 and len(candidates) > 1 and not best.distance < ratio * candidates[1].distance:
            continue
        i_more.append(row)
        j_more.append(best.trainIdx)
    return np.concatenate([i_sure, np.array(i_more, int)]), np.concatenate([j_sure, np.array(j_more, int)])


def _cross_check(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, tol: float, i_map: np.ndarray, i_live: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the forward matches that are also the backward best match (lowest index on ties).

    Without a strided argmin along columns: the forward candidates are set aside and the
    column minimum of the other rows taken; a candidate is surely the best when it is below
    those and below the column's other candidates by more than ``tol``, surely not when
    some value is below it by more than ``tol``; OpenCV decides the columns in between.
    """
    value = q[i_map, i_live].astype(np.float64)
    q[i_map, i_live] = np.inf  # q is not used after this
    others = q.min(axis=0).astype(np.float64)[i_live]
    order = np.lexsort((value, i_live))  # by column, then by value
    col, val, oth = i_live[order], value[order], others[order]
    first = np.r_[True, col[1:] != col[:-1]]  # the smallest candidate of its column
    group_min = val[np.maximum.accumulate(np.where(first, np.arange(len(col)), 0))]
    second = np.where(np.r_[~first[1:], False], np.r_[val[1:], np.inf], np.inf)  # the next candidate of the column
    far = val > np.minimum(oth, group_min) + tol
    sure = first & (val < oth - tol) & (val < second - tol)
    unsure = ~far & ~sure
    mutual = sure.copy()
    if unsure.any():
        cols = np.unique(col[unsure])
        back = np.full(len(b), -1)
        back[cols] = [m.trainIdx for m in cv2.BFMatcher(cv2.NORM_L2).match(b[cols], a)]
        mutual[unsure] = back[col[unsure]] == i_map[order][unsure]
    keep = order[mutual]
    return i_map[keep], i_live[keep]


def mutual_exact(dist: np.ndarray, i_map: np.ndarray, i_live: np.ndarray) -> np.ndarray:
    """Which forward matches ``(i_map, i_live)`` are also the backward best match, on a matrix
    whose values are OpenCV's distances exactly (``features._exact_distances``): the column's
    minimum, the lowest row index among equal values, as ``cv2.BFMatcher`` decides.

    The forward candidates are set to a value above every distance in ``dist`` (it is not used afterwards) and one column
    minimum of the other rows is taken; among a column's candidates only the smallest (the lowest
    index among equals) can win, and it wins unless another row is smaller, or equal with a lower
    index. One reduction instead of a full comparison and count (a strided argmin along columns
    is ~50x slower than a min).
    """
    value = dist[i_map, i_live].copy()
    dist[i_map, i_live] = _above_all(dist)
    others = dist.min(axis=0)[i_live]
    order = np.lexsort((i_map, value, i_live))  # by column, then value, then row
    col, val, row, oth = i_live[order], value[order], i_map[order], others[order]
    first = np.r_[True, col[1:] != col[:-1]]
    mutual = first & (val < oth)
    level = np.flatnonzero(first & (val == oth))  # a non-candidate row has the same distance: the lower index wins
    for k in level:
        mutual[k] = row[k] < int(np.argmax(dist[:, col[k]] == val[k]))
    out = np.zeros(len(i_map), bool)
    out[order] = mutual
    return out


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
