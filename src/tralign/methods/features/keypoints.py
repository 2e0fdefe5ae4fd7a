"""Keypoints of one image: detect, keep the best ``n_features``, describe (steps 1-2 of the
pipeline in ``tralign.methods.features``)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods.features.config import FeatureConfig

BINARY_DESCRIPTORS = {"orb", "brisk", "brief", "akaze", "beblid", "teblid", "freak", "latch", "grief"}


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
        from tralign.methods.features.grief import GriefExtractor, load_comparisons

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
