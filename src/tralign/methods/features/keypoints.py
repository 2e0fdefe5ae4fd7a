"""Keypoints of one image: detect, keep the best ``n_features``, describe (steps 1-2 of the
pipeline in ``tralign.methods.features``).

A detector is one entry of :data:`DETECTORS` (an OpenCV factory of one threshold and the
interval to search it in), a descriptor one entry of :data:`DESCRIPTORS` (a factory given the
config and the detector object, and whether it is binary); a detector that describes its own
keypoints in one pass (SURF) is one entry of :data:`EXTRACTORS`. Another module may add
entries before a method that names them is built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods.features.config import FeatureConfig
from tralign.methods.features.grief import GriefExtractor, load_comparisons

#: entries of ``Features.extra`` that hold one row per keypoint, in the keypoints' order (a learned matcher's
#: keypoints on its own input scale): ``subset`` keeps them aligned with the descriptors
PER_KEYPOINT_EXTRA = ("kpts",)


@dataclass
class Features:
    """Keypoints of one image: positions (N, 2) as (x, y), responses and descriptors."""

    xy: np.ndarray
    response: np.ndarray
    descriptors: np.ndarray
    binary: bool
    backend: str = "opencv"
    extra: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.xy)

    def subset(self, keep: np.ndarray) -> Features:
        """The keypoints ``keep`` selects (indices or a mask), with their per-keypoint ``extra`` entries."""
        extra = {k: v[keep] if k in PER_KEYPOINT_EXTRA else v for k, v in self.extra.items()}
        return replace(self, xy=self.xy[keep], response=self.response[keep], descriptors=self.descriptors[keep], extra=extra)


@dataclass(frozen=True)
class Detector:
    """An OpenCV keypoint detector made from one threshold; a higher threshold finds fewer keypoints."""

    create: Callable[[float], Any]  # threshold -> detector with detect(gray, mask)
    loosest: float  # the threshold that finds (nearly) everything: selection="response" ranks those
    low: float  # selection="threshold" searches [low, high]
    high: float
    integer: bool  # OpenCV takes the threshold as an integer
    capped: Callable[[int], Any] | None = None  # n -> a detector that keeps its own n best (native_limit)


@dataclass(frozen=True)
class Descriptor:
    """A descriptor extractor with OpenCV's ``compute(gray, keypoints)``, made for a detector's keypoints."""

    create: Callable[[FeatureConfig, Any], Any]  # (config, the detector object) -> extractor
    binary: bool  # compared by Hamming distance (otherwise L2)


# ORB caps its output at nfeatures; the cap is lifted so selection is ours to do, unless
# native_limit asks for ORB's own per-pyramid-level quota (GRIEF's tool).
_ORB_CAP = 20000

DETECTORS: dict[str, Detector] = {
    "sift": Detector(lambda t: cv2.SIFT_create(nfeatures=0, contrastThreshold=t), 1e-6, 1e-6, 0.3, False),
    "orb": Detector(
        lambda t: cv2.ORB_create(nfeatures=_ORB_CAP, fastThreshold=round(t)),
        0,
        0,
        120,
        True,
        capped=lambda n: cv2.ORB_create(nfeatures=n, fastThreshold=0),
    ),
    "kaze": Detector(lambda t: cv2.KAZE_create(threshold=t), 1e-6, 1e-6, 0.05, False),
    "akaze": Detector(lambda t: cv2.AKAZE_create(threshold=t), 1e-6, 1e-6, 0.05, False),
    "brisk": Detector(lambda t: cv2.BRISK_create(thresh=round(t)), 0, 0, 200, True),
    "star": Detector(lambda t: cv2.xfeatures2d.StarDetector_create(maxSize=45, responseThreshold=round(t)), 0, 0, 120, True),
    "agast": Detector(lambda t: cv2.AgastFeatureDetector_create(threshold=round(t), nonmaxSuppression=True), 0, 0, 120, True),
}


def _own(upright: Callable[[], Any] | None = None) -> Callable[[FeatureConfig, Any], Any]:
    """The detector's own descriptor: the detector object itself (its upright variant on request)."""

    def create(cfg: FeatureConfig, detector: Any) -> Any:
        if cfg.detector != cfg.descriptor:
            raise ConfigError(f"descriptor {cfg.descriptor!r} cannot be combined with detector {cfg.detector!r}")
        return upright() if upright is not None and cfg.upright else detector

    return create


def _learned_binary(cfg: FeatureConfig, detector: Any) -> Any:
    # Scale factors from OpenCV's documentation: 1.0 suits ORB keypoints, 5.0 AGAST/BRISK/AKAZE.
    scale = {"orb": 1.0, "sift": 6.75, "kaze": 6.25}.get(cfg.detector, 5.0)
    create = cv2.xfeatures2d.BEBLID_create if cfg.descriptor == "beblid" else cv2.xfeatures2d.TEBLID_create
    return create(scale)


def _grief(cfg: FeatureConfig, detector: Any) -> Any:
    if not cfg.comparisons:
        raise ConfigError("descriptor 'grief' needs comparisons=FILE (x1 y1 x2 y2 per line), a shipped name or 'brief'")
    return GriefExtractor(load_comparisons(cfg.comparisons)[0])


DESCRIPTORS: dict[str, Descriptor] = {
    "sift": Descriptor(lambda cfg, det: det if cfg.detector == "sift" else cv2.SIFT_create(), binary=False),
    "orb": Descriptor(_own(), binary=True),
    "kaze": Descriptor(_own(upright=lambda: cv2.KAZE_create(upright=True)), binary=False),
    "akaze": Descriptor(_own(upright=lambda: cv2.AKAZE_create(descriptor_type=cv2.AKAZE_DESCRIPTOR_MLDB_UPRIGHT)), binary=True),
    "brisk": Descriptor(_own(), binary=True),
    "brief": Descriptor(lambda cfg, det: cv2.xfeatures2d.BriefDescriptorExtractor_create(32), binary=True),
    "beblid": Descriptor(_learned_binary, binary=True),
    "teblid": Descriptor(_learned_binary, binary=True),
    "freak": Descriptor(lambda cfg, det: cv2.xfeatures2d.FREAK_create(), binary=True),
    "grief": Descriptor(_grief, binary=True),
}
BINARY_DESCRIPTORS = {name for name, d in DESCRIPTORS.items() if d.binary}


def _make_descriptor(cfg: FeatureConfig, detector: Any) -> Any:
    if cfg.descriptor not in DESCRIPTORS:
        raise ConfigError(f"descriptor {cfg.descriptor!r} cannot be combined with detector {cfg.detector!r}")
    return DESCRIPTORS[cfg.descriptor].create(cfg, detector)


def response_order(kps: list[Any]) -> np.ndarray:
    """Indices of ``kps`` by falling detector response (stable: equal responses keep their order)."""
    return np.argsort([-kp.response for kp in kps], kind="stable")


def detect(cfg: FeatureConfig, gray: np.ndarray) -> tuple[list[Any], Any]:
    """``(keypoints, the detector object)`` of ``cfg.detector`` on a grayscale image, before the
    top-``n_features`` cut: all of them (``selection="response"``), those at the highest threshold
    that still finds ``n_features`` (``"threshold"``), or the detector's own ``n_features`` (``native_limit``)."""
    entry = DETECTORS[cfg.detector]
    factory, loosest, low, high, integer = entry.create, entry.loosest, entry.low, entry.high, entry.integer
    if cfg.native_limit:
        if entry.capped is None:
            raise ConfigError("native_limit is only supported for the ORB detector")
        detector = entry.capped(cfg.n_features)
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
    ranked = kps if cfg.native_limit else [kps[i] for i in response_order(kps)]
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
    keep = np.arange(min(len(described), cfg.n_features)) if cfg.native_limit else response_order(described)[: cfg.n_features]
    if len(keep) == len(described) and np.array_equal(keep, np.arange(len(keep))):
        return described, desc  # already in order, all kept (the usual case): no copies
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
    kps = [kps[i] for i in response_order(kps)[: cfg.n_features]]
    kps, desc = surf.compute(gray, kps)
    return _features_from_cv(kps, desc, binary=False, backend="opencv-nonfree")


def _extract_surf(cfg: FeatureConfig, gray: np.ndarray) -> Features:
    backend = _surf_backend(cfg.surf_backend)
    return _extract_surf_mahotas(cfg, gray) if backend == "mahotas" else _extract_surf_opencv(cfg, gray)


#: detectors that describe their own keypoints in one pass (the descriptor field is not used)
EXTRACTORS: dict[str, Callable[[FeatureConfig, np.ndarray], Features]] = {"surf": _extract_surf}


def _features_from_cv(kps: Any, desc: np.ndarray | None, binary: bool, backend: str = "opencv") -> Features:
    kps = list(kps) if kps is not None else []
    if desc is None or len(kps) == 0:
        width = 32 if binary else 128
        return Features(np.zeros((0, 2)), np.zeros(0), np.zeros((0, width), np.uint8 if binary else np.float32), binary, backend)
    # KeyPoint.pt is float32 in OpenCV: the converted array holds the same values as [kp.pt for kp in kps]
    xy = cv2.KeyPoint_convert(kps).astype(np.float64).reshape(-1, 2)
    response = np.array([kp.response for kp in kps], dtype=np.float64)
    return Features(xy, response, desc, binary, backend)


def to_image_pixels(kpts: np.ndarray, image_hw: tuple[int, ...], small_hw: tuple[int, ...]) -> np.ndarray:
    """Keypoints ``(N, 2)`` found in a resized copy of size ``small_hw`` in pixels of the image
    as given (pixel centres: ``x_full + 0.5 = (x_small + 0.5) * ratio``)."""
    if not len(kpts):
        return np.zeros((0, 2))
    ratio = np.array([image_hw[1] / small_hw[1], image_hw[0] / small_hw[0]])
    return (np.asarray(kpts).reshape(-1, 2) + 0.5) * ratio - 0.5


def at_reference_width(gray: np.ndarray, width: float) -> np.ndarray:
    """``gray`` resized to ``width`` px wide, aspect kept (INTER_AREA down, INTER_LINEAR up); itself at that width."""
    h, w = gray.shape[:2]
    new_w = max(1, round(width))
    if new_w == w:
        return gray
    size = (new_w, max(1, round(h * new_w / w)))
    return cv2.resize(gray, size, interpolation=cv2.INTER_AREA if new_w < w else cv2.INTER_LINEAR)


def reference_scale(feats: Features) -> tuple[float, float] | None:
    """``(x, y)`` factors from pixels of the image as given to reference pixels, for features found at a
    ``reference_width`` other than the image's; None otherwise (nothing is converted then)."""
    scale = feats.extra.get("reference_scale")
    return None if scale is None else (float(scale[0]), float(scale[1]))


def image_height(feats: Features) -> int:
    """The height in px of the image the features were found on (as given, before any resizing)."""
    height = feats.extra.get("image_height")
    if height is None:
        # features made before the height was kept (a cache, an outside extractor): a gate without it would guess
        raise ConfigError("reference_height needs the image's height, which these features do not keep")
    return int(height)


def extract_features(cfg: FeatureConfig, img: np.ndarray) -> Features:
    """Detect, select and describe the ``n_features`` best keypoints of an image; with ``reference_width``
    on a copy that wide, the keypoints mapped back to pixels of the image as given."""
    gray = to_gray(img)
    feats = None
    if cfg.reference_width is not None:
        small = at_reference_width(gray, cfg.reference_width)
        if small is not gray:
            feats = _extract(cfg, small)
            feats.xy = to_image_pixels(feats.xy, gray.shape[:2], small.shape[:2])
            feats.extra["reference_scale"] = (small.shape[1] / gray.shape[1], small.shape[0] / gray.shape[0])
    if feats is None:
        feats = _extract(cfg, gray)
    feats.extra["image_height"] = gray.shape[0]
    return feats


def _extract(cfg: FeatureConfig, gray: np.ndarray) -> Features:
    if cfg.detector in EXTRACTORS:
        feats = EXTRACTORS[cfg.detector](cfg, gray)
    else:
        if cfg.detector not in DETECTORS:
            raise ConfigError(f"unknown detector {cfg.detector!r}; known: {', '.join([*sorted(DETECTORS), *sorted(EXTRACTORS)])}")
        kps, detector = detect(cfg, gray)
        kps, desc = _describe_top(cfg, gray, kps, detector)
        feats = _features_from_cv(kps, desc, binary=cfg.descriptor in BINARY_DESCRIPTORS)
    return feats
