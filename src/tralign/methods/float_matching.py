"""Brute-force L2 matching of non-integer float descriptors (XFeat, KAZE, SURF) from one GEMM,
with exactly the matches of OpenCV's two passes (``cv2.BFMatcher(NORM_L2)``: forward 2-NN and
the ratio test, backward cross-check, ties to the lower index).

OpenCV's distance is ``float32(sqrt(q))`` with ``q`` the float32 sum of ``(a_k - b_k)^2``; a GEMM
``|a|^2 + |b|^2 - 2 a.b`` gives the same ``q`` only up to rounding, so its decisions are used only
where rounding cannot change them. With ``E`` a bound on ``|GEMM value - q_opencv|`` for every
entry (both roundings, Higham's ``gamma_n`` bound of a float32 sum of ``n`` terms in any order),
a decision is certain when the values it compares are more than ``2 E`` apart, plus two ulps
of the square root (distinct ``q`` can round to the same float32 distance, which is a tie for
OpenCV). The rows (forward) and columns (backward) where some decision is not certain are
matched again by OpenCV itself, so they are OpenCV's answers by construction; on XFeat's
descriptors of real images that is a few rows per pair (``tests/test_features.py``).
"""

from __future__ import annotations

import cv2
import numpy as np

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
        if k == 2 and len(candidates) > 1 and not best.distance < ratio * candidates[1].distance:  # type: ignore[operator]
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

    The forward candidates are set to +inf in ``dist`` (it is not used afterwards) and one column
    minimum of the other rows is taken; among a column's candidates only the smallest (the lowest
    index among equals) can win, and it wins unless another row is smaller, or equal with a lower
    index. One reduction instead of a full comparison and count (a strided argmin along columns
    is ~50x slower than a min).
    """
    value = dist[i_map, i_live].copy()
    dist[i_map, i_live] = np.inf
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
