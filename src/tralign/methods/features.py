"""Feature-matching alignment with histogram voting (thesis Algorithm 1, GRIEF, BearNav).

The pipeline for one pair is:

1. detect keypoints and keep the best ``n_features`` per image, either by detector
   response (``selection="response"``, as GRIEF's evaluation tool does) or by a binary
   search of the detector threshold until about ``n_features`` are found
   (``selection="threshold"``, the thesis's way). The two differ when the detector's
   threshold does not order keypoints the way its response does (ORB's FAST threshold,
   BRISK's AGAST score across octaves), and in cost: the search runs the detector ~10 times;
2. describe them (upright where the descriptor allows, ``upright=True``);
3. match with the descriptor's norm (Hamming for binary, L2 for float) using a
   cross-check, a ratio test, or both;
4. drop matches whose vertical displacement ``|dy|`` is ``max_dy`` or more;
5. vote the horizontal displacements ``dx = x_live - x_map`` into a histogram of
   ``bin_width``-px bins over ``[-vote_range, vote_range]``, tried at ``n_offsets``
   sub-bin offsets; the fullest bin wins;
6. the estimate is the mean ``dx`` of the matches in the winning bin, or, with
   ``inlier_radius`` set (BearNav), of the matches within that radius of the bin centre;
7. ``Estimate.confidence`` is the winner's distinctness ``1 - (R + 1) / (W + 1)``: ``W`` the
   votes in the winning bin, ``R`` those in the fullest bin whose centre is more than 35 px
   (the failure threshold) from the estimate, in the winning offset's histogram; the
   pseudo-count 1 keeps a one- or two-vote winner from looking certain
   (``tralign.evaluation.confidence.peak_distinctness``).

The returned shift follows tralign's convention: ``x_live - x_map`` in pixels.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods.base import Aligner
from tralign.types import Estimate

BINARY_DESCRIPTORS = {"orb", "brisk", "brief", "akaze", "beblid", "teblid", "freak", "latch", "grief"}


@dataclass(frozen=True)
class FeatureConfig:
    """Every knob of the feature-matching aligner; presets are instances of this."""

    detector: str
    descriptor: str
    n_features: int = 500
    selection: str = "response"  # "response" | "threshold"
    upright: bool = False
    native_limit: bool = False  # let the detector pick its own n_features (ORB's per-level quota)
    surf_backend: str = "auto"  # "auto" | "mahotas" | "opencv"
    comparisons: str | None = None  # descriptor "grief": a comparisons file, a shipped name, or "brief"
    # matching
    cross_check: bool = True
    ratio: float | None = None  # Lowe's ratio test on the 2 nearest neighbours; 1.0 rejects ties only
    max_dy: float = 50.0  # matches with |dy| >= max_dy are dropped
    # voting
    bin_width: float = 20.0
    vote_range: float = 1000.0
    n_offsets: int = 1
    inlier_radius: float | None = None
    min_matches: int = 1  # fewer matches after gating -> no estimate
    min_inliers: int = 1  # fewer votes for the winner -> no estimate

    def __post_init__(self) -> None:
        if self.selection not in ("response", "threshold"):
            raise ConfigError(f"selection must be 'response' or 'threshold', not {self.selection!r}")
        if self.n_features < 1:
            raise ConfigError("n_features must be >= 1")
        if self.bin_width <= 0 or self.vote_range <= 0 or self.n_offsets < 1:
            raise ConfigError("bin_width and vote_range must be > 0 and n_offsets >= 1")
        if self.ratio is not None and not 0 < self.ratio <= 1:
            raise ConfigError("ratio must be in (0, 1]")


@dataclass
class Features:
    """Keypoints of one image: positions (N, 2) as (x, y), responses and descriptors."""

    xy: np.ndarray
    response: np.ndarray
    descriptors: np.ndarray
    binary: bool
    backend: str = "opencv"
    extract_ms: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.xy)

    def subset(self, keep: np.ndarray) -> Features:
        return replace(self, xy=self.xy[keep], response=self.response[keep], descriptors=self.descriptors[keep])


# --- detection -------------------------------------------------------------------------


# Each detector: a factory taking a threshold, the threshold that finds (nearly) everything,
# the search interval, and whether a higher threshold means fewer keypoints.
def _sift(t: float) -> Any:
    return cv2.SIFT_create(nfeatures=0, contrastThreshold=t)


def _orb(t: float, cap: int = 20000) -> Any:
    # ORB caps its output at nfeatures; the cap is lifted so selection is ours to do,
    # unless native_limit asks for ORB's own per-pyramid-level quota (GRIEF's tool).
    return cv2.ORB_create(nfeatures=cap, fastThreshold=int(round(t)))


def _kaze(t: float) -> Any:
    return cv2.KAZE_create(threshold=t)


def _akaze(t: float) -> Any:
    return cv2.AKAZE_create(threshold=t)


def _brisk(t: float) -> Any:
    return cv2.BRISK_create(thresh=int(round(t)))


def _star(t: float) -> Any:
    return cv2.xfeatures2d.StarDetector_create(maxSize=45, responseThreshold=int(round(t)))


def _agast(t: float) -> Any:
    return cv2.AgastFeatureDetector_create(threshold=int(round(t)), nonmaxSuppression=True)


DETECTORS: dict[str, tuple[Any, float, float, float, bool]] = {
    # name: (factory, "find everything" threshold, search low, search high, integer)
    "sift": (_sift, 1e-6, 1e-6, 0.3, False),
    "orb": (_orb, 0, 0, 120, True),
    "kaze": (_kaze, 1e-6, 1e-6, 0.05, False),
    "akaze": (_akaze, 1e-6, 1e-6, 0.05, False),
    "brisk": (_brisk, 0, 0, 200, True),
    "star": (_star, 0, 0, 120, True),
    "agast": (_agast, 0, 0, 120, True),
}


def _make_descriptor(cfg: FeatureConfig, detector: Any) -> Any:
    name = cfg.descriptor
    if name == cfg.detector and name in ("sift", "orb", "kaze", "akaze", "brisk"):
        if name == "kaze" and cfg.upright:
            return cv2.KAZE_create(upright=True)
        if name == "akaze" and cfg.upright:
            return cv2.AKAZE_create(descriptor_type=cv2.AKAZE_DESCRIPTOR_MLDB_UPRIGHT)
        return detector
    if name == "sift":
        return cv2.SIFT_create()
    if name == "brief":
        return cv2.xfeatures2d.BriefDescriptorExtractor_create(32)
    if name in ("beblid", "teblid"):
        # Scale factors from OpenCV's documentation: 1.0 suits ORB keypoints, 5.0 AGAST/BRISK/AKAZE.
        scale = {"orb": 1.0, "sift": 6.75, "kaze": 6.25}.get(cfg.detector, 5.0)
        create = cv2.xfeatures2d.BEBLID_create if name == "beblid" else cv2.xfeatures2d.TEBLID_create
        return create(scale)
    if name == "freak":
        return cv2.xfeatures2d.FREAK_create()
    if name == "grief":
        from tralign.methods.grief_descriptor import GriefExtractor, load_comparisons

        if not cfg.comparisons:
            raise ConfigError("descriptor 'grief' needs comparisons=FILE (x1 y1 x2 y2 per line), a shipped name or 'brief'")
        return GriefExtractor(load_comparisons(cfg.comparisons)[0])
    raise ConfigError(f"descriptor {name!r} cannot be combined with detector {cfg.detector!r}")


def _response_order(kps: list[Any]) -> np.ndarray:
    return np.argsort([-kp.response for kp in kps], kind="stable")


def _detect(cfg: FeatureConfig, gray: np.ndarray) -> tuple[list[Any], Any]:
    factory, loosest, low, high, integer = DETECTORS[cfg.detector]
    if cfg.native_limit:
        if cfg.detector != "orb":
            raise ConfigError("native_limit is only supported for the ORB detector")
        detector = _orb(loosest, cap=cfg.n_features)
        return list(detector.detect(gray, None)), detector
    if cfg.selection == "response":
        detector = factory(loosest)
        return list(detector.detect(gray, None)), detector
    # Threshold search: the highest threshold that still yields >= n_features keypoints.
    detector = factory(low)
    kps = list(detector.detect(gray, None))
    if len(kps) <= cfg.n_features:
        return kps, detector
    best_kps, best_detector = kps, detector
    for _ in range(12):
        mid = (low + high) / 2 if not integer else float(int((low + high) // 2))
        if integer and (high - low) <= 1:
            break
        detector = factory(mid)
        kps = list(detector.detect(gray, None))
        if len(kps) >= cfg.n_features:
            low, best_kps, best_detector = mid, kps, detector
            if len(kps) <= cfg.n_features * 1.05:
                break
        else:
            high = mid
    return best_kps, best_detector


def _describe_top(cfg: FeatureConfig, gray: np.ndarray, kps: list[Any], detector: Any) -> tuple[list[Any], np.ndarray | None]:
    """Describe the strongest keypoints until ``n_features`` descriptors survive.

    Descriptors may drop keypoints near the border, so the strongest ``n`` keypoints can
    yield fewer than ``n`` descriptors; the next strongest then fill in.
    """
    # ORB under its native quota keeps ORB's pyramid-level order, as GRIEF's tool does.
    ranked = kps if cfg.native_limit else [kps[i] for i in _response_order(kps)]
    if cfg.upright:
        for kp in ranked:
            kp.angle = 0.0
    extractor = _make_descriptor(cfg, detector)
    take = cfg.n_features
    while True:
        chosen = ranked[:take]
        described, desc = extractor.compute(gray, chosen)
        described = list(described) if described is not None else []
        if desc is None or len(described) >= cfg.n_features or take >= len(ranked):
            break
        take = min(len(ranked), take * 2)
    if desc is None:
        return [], None
    # compute() keeps input order for survivors, but re-rank in case an extractor reorders.
    keep = np.arange(min(len(described), cfg.n_features)) if cfg.native_limit else _response_order(described)[: cfg.n_features]
    return [described[i] for i in keep], desc[keep]


def _surf_backend(requested: str) -> str:
    if requested in ("mahotas", "opencv"):
        if requested == "opencv" and not opencv_has_surf():
            raise ConfigError("this OpenCV build has no nonfree SURF; use surf_backend=mahotas")
        return requested
    return "opencv" if opencv_has_surf() else "mahotas"


_SURF_CHECK: bool | None = None


def opencv_has_surf() -> bool:
    global _SURF_CHECK
    if _SURF_CHECK is None:
        try:
            cv2.xfeatures2d.SURF_create()
            _SURF_CHECK = True
        except (cv2.error, AttributeError):
            _SURF_CHECK = False
    return _SURF_CHECK


def _extract_surf_mahotas(cfg: FeatureConfig, gray: np.ndarray) -> Features:
    import mahotas.features.surf as msurf

    # mahotas only considers its `max_points` strongest responses; ask for headroom so
    # the ones it filters out do not leave us short, then rank and cut ourselves.
    points = msurf.surf(gray.astype(np.float64), threshold=0.0, max_points=int(cfg.n_features * 1.25))
    if len(points) == 0:
        return Features(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 64), np.float32), False, "mahotas")
    order = np.argsort(-points[:, 3], kind="stable")[: cfg.n_features]
    points = points[order]
    return Features(
        xy=points[:, [1, 0]].astype(np.float64),
        response=points[:, 3].astype(np.float64),
        descriptors=np.ascontiguousarray(points[:, 6:], dtype=np.float32),
        binary=False,
        backend="mahotas",
    )


def _extract_surf_opencv(cfg: FeatureConfig, gray: np.ndarray) -> Features:
    surf = cv2.xfeatures2d.SURF_create(hessianThreshold=0.0, upright=cfg.upright)
    kps = list(surf.detect(gray, None))
    kps = [kps[i] for i in _response_order(kps)[: cfg.n_features]]
    kps, desc = surf.compute(gray, kps)
    return _features_from_cv(kps, desc, binary=False, backend="opencv-nonfree")


def _features_from_cv(kps: Any, desc: np.ndarray | None, binary: bool, backend: str = "opencv") -> Features:
    kps = list(kps) if kps is not None else []
    if desc is None or len(kps) == 0:
        width = 32 if binary else 128
        return Features(np.zeros((0, 2)), np.zeros(0), np.zeros((0, width), np.uint8 if binary else np.float32), binary, backend)
    xy = np.array([kp.pt for kp in kps], dtype=np.float64)
    response = np.array([kp.response for kp in kps], dtype=np.float64)
    return Features(xy, response, desc, binary, backend)


def extract_features(cfg: FeatureConfig, img: np.ndarray) -> Features:
    """Detect, select and describe the ``n_features`` best keypoints of an image."""
    gray = to_gray(img)
    start = time.perf_counter()
    if cfg.detector == "surf":
        backend = _surf_backend(cfg.surf_backend)
        feats = _extract_surf_mahotas(cfg, gray) if backend == "mahotas" else _extract_surf_opencv(cfg, gray)
    else:
        if cfg.detector not in DETECTORS:
            raise ConfigError(f"unknown detector {cfg.detector!r}; known: {', '.join(sorted(DETECTORS) + ['surf'])}")
        kps, detector = _detect(cfg, gray)
        kps, desc = _describe_top(cfg, gray, kps, detector)
        feats = _features_from_cv(kps, desc, binary=cfg.descriptor in BINARY_DESCRIPTORS)
    feats.extract_ms = (time.perf_counter() - start) * 1000
    return feats


# --- matching and voting ---------------------------------------------------------------


def match_features(cfg: FeatureConfig, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(i_map, i_live)`` of the accepted matches.

    Equal, index for index, to OpenCV's brute-force matcher run forward (2-NN and the ratio
    test, ties to the lower index) and backward (cross-check), but from one distance matrix
    per pair instead of two full passes: a GEMM that is exact for the descriptors of
    :func:`_exact_distances` (see there). Other float descriptors take a GEMM whose uncertain
    decisions OpenCV redoes (:mod:`tralign.methods.float_matching`); the rest OpenCV's two passes.
    """
    empty = (np.zeros(0, int), np.zeros(0, int))
    if len(map_feats) == 0 or len(live_feats) == 0:
        return empty
    a, b = map_feats.descriptors, live_feats.descriptors
    exact = _exact_distances(a, b, map_feats.binary)
    if exact is None:
        if not map_feats.binary:  # non-integer floats (XFeat, KAZE, SURF): one GEMM, unsure rows and columns by OpenCV
            from tralign.methods.float_matching import match_float_descriptors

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
        dist[rows, best] = np.inf  # the second neighbour is the row's minimum without the best
        second = to_distance(dist.min(axis=1))
        dist[rows, best] = best_value  # restore for the backward pass
        keep = to_distance(best_value) < cfg.ratio * second  # ties fail with ratio 1.0, as in the two-pass matcher
    i_map, i_live = rows[keep], best[keep]
    if cfg.cross_check and len(i_map):
        from tralign.methods.float_matching import mutual_exact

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
    that radius of the bin centre. Votes outside the range are ignored.

    ``weights`` (optional, one per vote, >= 0) make each vote count by its weight in the
    histogram and in the mean; votes of weight 0 are not inliers. Without weights the
    result is exactly the unweighted vote.
    """
    dx = np.asarray(dx, dtype=np.float64)
    if weights is not None:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != dx.shape:
            raise ConfigError(f"vote weights have shape {weights.shape}, votes {dx.shape}")
    n_bins = int(np.ceil(2 * vote_range / bin_width))
    best_count, best_edges, best_counts, best_bin = -1, None, None, 0
    if weights is None:  # every offset's counts at once, the same integers (tralign.methods.vote_counts)
        from tralign.methods.vote_counts import vote_offsets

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
        if not inliers.any():
            return Vote(None, inliers, best_edges, best_counts)
        return Vote(float(np.average(dx[inliers], weights=weights[inliers])), inliers, best_edges, best_counts)
    return Vote(float(dx[inliers].mean()), inliers, best_edges, best_counts)


class FeatureAligner(Aligner):
    """Feature matching + histogram voting. See the module docstring for the pipeline."""

    def __init__(self, name: str, config: FeatureConfig):
        self.name = name
        self.feature_config = config

    def config(self) -> dict[str, Any]:
        return {"class": "FeatureAligner", **asdict(self.feature_config)}

    def prepare(self, img: np.ndarray) -> Features:
        return extract_features(self.feature_config, img)

    def compare(self, map_feats: Features, live_feats: Features) -> Estimate:
        info: dict[str, Any] = {"backend": map_feats.backend, "n_map": len(map_feats), "n_live": len(live_feats)}
        dx, i_map, i_live = self.gated_matches(map_feats, live_feats)
        info["match_idx"] = (i_map, i_live)
        return self.vote(dx, info)

    def match(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
        """``(i_map, i_live)`` of the accepted matches; learned matchers (LightGlue) override it."""
        return match_features(self.feature_config, map_feats, live_feats)

    def gated_matches(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dx, i_map, i_live)`` of the matches with ``|dy| < max_dy``; ``dx = x_live - x_map``."""
        cfg = self.feature_config
        i_map, i_live = self.match(map_feats, live_feats)
        d = live_feats.xy[i_live] - map_feats.xy[i_map] if len(i_map) else np.zeros((0, 2))
        gate = np.abs(d[:, 1]) < cfg.max_dy
        return d[gate, 0], i_map[gate], i_live[gate]

    def vote(self, dx: np.ndarray, info: dict[str, Any], weights: np.ndarray | None = None, after: str = "gating") -> Estimate:
        """The histogram vote on gated displacements, or "no estimate" with the reason.

        ``weights`` (one per vote) are used by heat-map modifiers; the score is then the
        summed weight of the inliers instead of their count.
        """
        cfg = self.feature_config
        if len(dx) < cfg.min_matches or len(dx) == 0:
            return Estimate.none(f"{len(dx)} matches after {after} (< {max(cfg.min_matches, 1)})", n_matches=len(dx), info=info)
        vote = vote_histogram(dx, cfg.bin_width, cfg.vote_range, cfg.n_offsets, cfg.inlier_radius, weights=weights)
        n_in = int(vote.inliers.sum())
        info["inliers"] = vote.inliers
        hist = (vote.edges, vote.counts)
        if vote.shift is None or n_in < cfg.min_inliers:
            return Estimate.none(
                f"{n_in} inliers (< {cfg.min_inliers})", n_matches=len(dx), n_inliers=n_in, info=info, histogram=hist
            )
        score = float(n_in) if weights is None else float(weights[vote.inliers].sum())
        # kept for fusion, which re-votes every member's displacements on one shift axis
        info["dx"], info["vote_weights"] = dx, weights
        confidence = vote_confidence(vote)
        return Estimate(
            shift=vote.shift, score=score, confidence=confidence, n_matches=len(dx), n_inliers=n_in, info=info, histogram=hist
        )


def vote_confidence(vote: Vote) -> float:
    """Distinctness of the winning bin against the fullest bin far from it (module docstring, step 7)."""
    from tralign.evaluation.confidence import peak_distinctness

    assert vote.shift is not None
    centres = (vote.edges[:-1] + vote.edges[1:]) / 2
    return peak_distinctness(centres, vote.counts, vote.shift, prior=1.0)


def feature_preset(name: str, **params: Any) -> Any:
    """A registry factory for a named preset; keyword overrides replace preset fields."""
    base = FeatureConfig(**params)

    def factory(**overrides: Any) -> FeatureAligner:
        unknown = set(overrides) - set(asdict(base))
        if unknown:
            raise ConfigError(f"{name}: unknown parameter(s) {', '.join(sorted(unknown))}; known: {', '.join(asdict(base))}")
        return FeatureAligner(name, replace(base, **overrides))

    factory.__doc__ = f"{params['detector'].upper()}/{params['descriptor'].upper()} feature matching, N={base.n_features}"
    factory.defaults = asdict(base)  # type: ignore[attr-defined]
    return factory


# Shared preset families, so each method file states only what is specific to it.
THESIS = dict(n_features=500, cross_check=True, ratio=None, max_dy=50.0, bin_width=20.0, vote_range=1000.0, n_offsets=1)
GRIEF = dict(
    n_features=1600, upright=True, cross_check=True, ratio=1.0, max_dy=100.0, bin_width=20.0, vote_range=1000.0, n_offsets=20
)
