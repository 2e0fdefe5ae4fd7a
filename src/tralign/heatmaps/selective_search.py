"""Selective Search density heat maps (thesis §3.2.1).

OpenCV's Selective Search (``cv2.ximgproc.segmentation``, Uijlings et al. 2013) greedily
merges graph-based segments by a similarity that sums colour, texture, size and fill terms
(thesis eq. 1–5) and returns the bounding box of every region it forms. The heat map is
the number of boxes covering each pixel, optionally Gaussian-blurred, min-max normalised
to ``[0, 1]`` (a map with no contrast, e.g. no boxes, is all ones: it selects nothing).

Selective Search runs on a copy downscaled to ``width`` pixels (256 by default: about
0.4 s per 1024x384 image in ``fast`` mode on one core, against 1.4 s at 512); the boxes
are scaled back to the input's pixels. The boxes are cached on disk per image content and
Selective Search configuration (:mod:`tralign.heatmaps.cache`), so the blur and the way
the map is used can change without re-running the search.
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tralign.errors import ConfigError
from tralign.heatmaps.cache import ArrayCache

MODES = ("fast", "quality", "single")
STRATEGIES = ("color", "texture", "size", "fill")


@dataclass(frozen=True)
class SelectiveSearchConfig:
    """``mode``: OpenCV's ``fast`` or ``quality`` presets (several colour spaces, segmentation
    scales and strategy mixes), or ``single``: one graph segmentation (``k``, ``sigma``) of the
    BGR image merged with the equal-weight sum of ``strategies`` — the thesis's eq. 1 (``k``,
    ``sigma`` and ``strategies`` are refused with the presets, which do not read them).
    ``width``: the width Selective Search runs at (``None`` or 0: full size).
    ``max_boxes``: keep only the first boxes OpenCV returns (``None``: all). OpenCV ranks them by
    region level times a number from the C library's ``rand()``, which :func:`selective_search_boxes`
    seeds before every search, so the same image and configuration give the same first boxes."""

    mode: str = "fast"
    width: int | None = 256
    strategies: tuple[str, ...] = field(default=STRATEGIES)
    k: float = 150.0
    sigma: float = 0.8
    max_boxes: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"selective search: mode must be one of {', '.join(MODES)}, not {self.mode!r}")
        bad = set(self.strategies) - set(STRATEGIES)
        if bad or not self.strategies:
            raise ConfigError(f"selective search: strategies must be a non-empty subset of {', '.join(STRATEGIES)}")
        if self.width is not None and self.width < 0:
            raise ConfigError("selective search: width must be >= 0")
        # OpenCV's fast and quality presets bring their own segmentations and strategies: these
        # were accepted there (ss_mode=quality,strategies=color/size) and changed nothing.
        if self.mode != "single":
            default = SelectiveSearchConfig.__dataclass_fields__
            given = [name for name in ("k", "sigma") if getattr(self, name) != default[name].default]
            given += ["strategies"] if set(self.strategies) != set(STRATEGIES) else []
            if given:
                raise ConfigError(
                    f"selective search: {', '.join(given)} {'is' if len(given) == 1 else 'are'} read by mode single "
                    f"only (ss_mode=single in a method spec), not by OpenCV's {self.mode} preset"
                )
        # a negative sigma was taken for 0 (no smoothing) without a word
        if not (self.k >= 0 and self.sigma >= 0):
            raise ConfigError(f"selective search: k and sigma must be >= 0, not k={self.k}, sigma={self.sigma}")
        # A negative count went into boxes[:max_boxes] and silently dropped the *last* boxes.
        if self.max_boxes is not None and self.max_boxes < 0:
            raise ConfigError(f"selective search: max_boxes must be >= 0 (or None: all), not {self.max_boxes}")

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        d["strategies"] = list(self.strategies)
        return d


#: one search at a time per process while the C library's rand() is seeded and drawn from
_RAND_LOCK = threading.Lock()


def _seed_c_rand() -> None:
    try:
        ctypes.CDLL(None).srand(0)
    except (OSError, AttributeError, TypeError):  # no C library to reach (not POSIX): the order stays OpenCV's
        pass


def _as_bgr(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img


def _run(img: np.ndarray, cfg: SelectiveSearchConfig) -> np.ndarray:
    seg = cv2.ximgproc.segmentation
    ss = seg.createSelectiveSearchSegmentation()
    ss.setBaseImage(img)
    if cfg.mode == "fast":
        ss.switchToSelectiveSearchFast()
    elif cfg.mode == "quality":
        ss.switchToSelectiveSearchQuality()
    else:
        ss.clearImages()
        ss.addImage(img)
        ss.clearGraphSegmentations()
        ss.addGraphSegmentation(seg.createGraphSegmentation(sigma=cfg.sigma, k=cfg.k))
        ss.clearStrategies()
        makers = {
            "color": seg.createSelectiveSearchSegmentationStrategyColor,
            "texture": seg.createSelectiveSearchSegmentationStrategyTexture,
            "size": seg.createSelectiveSearchSegmentationStrategySize,
            "fill": seg.createSelectiveSearchSegmentationStrategyFill,
        }
        parts = [makers[name]() for name in cfg.strategies]
        multiple = seg.createSelectiveSearchSegmentationStrategyMultiple()
        for part in parts:
            multiple.addStrategy(part, 1.0 / len(parts))
        ss.addStrategy(multiple)
    # OpenCV ranks the regions by level * rand() (unseeded): the first max_boxes were a different
    # random subset on every call, and the on-disk cache kept whichever draw came first.
    with _RAND_LOCK:
        _seed_c_rand()
        boxes = ss.process()
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def selective_search_boxes(img: np.ndarray, cfg: SelectiveSearchConfig | None = None) -> np.ndarray:
    """Boxes ``(N, 4)`` as ``x, y, w, h`` in the input image's pixels (float32), of a uint8 gray or BGR image."""
    cfg = cfg or SelectiveSearchConfig()
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3) or img.size == 0:
        # OpenCV's own refusals (uint16, float64, (H, W, 1)) are unreadable assertions
        raise ConfigError(f"selective search: expected a uint8 grayscale or BGR image, got {img.dtype} with shape {img.shape}")
    bgr = _as_bgr(img)
    h, w = bgr.shape[:2]
    scale = 1.0
    if cfg.width and cfg.width < w:
        scale = cfg.width / w
        small = cv2.resize(bgr, (cfg.width, max(1, int(round(h * scale)))), interpolation=cv2.INTER_AREA)
    else:
        small = bgr
    boxes = _run(small, cfg)
    if cfg.max_boxes is not None:
        boxes = boxes[: cfg.max_boxes]
    sx, sy = w / small.shape[1], h / small.shape[0]
    return (boxes * np.array([sx, sy, sx, sy])).astype(np.float32)


def density_map(boxes: np.ndarray, shape: tuple[int, int], blur_sigma: float = 0.0) -> np.ndarray:
    """Per-pixel count of covering boxes, blurred (``blur_sigma`` px; 0: none), scaled to [0, 1]."""
    if not blur_sigma >= 0:  # a negative sigma was read as 0 (no blur) without a word
        raise ConfigError(f"selective search: blur must be >= 0 px (0: none), not {blur_sigma}")
    h, w = shape
    # A 2-D difference array makes the count O(boxes + pixels) instead of O(boxes * area).
    diff = np.zeros((h + 1, w + 1), np.float64)
    if len(boxes):
        x0 = np.clip(np.floor(boxes[:, 0]), 0, w).astype(int)
        y0 = np.clip(np.floor(boxes[:, 1]), 0, h).astype(int)
        x1 = np.clip(np.ceil(boxes[:, 0] + boxes[:, 2]), 0, w).astype(int)
        y1 = np.clip(np.ceil(boxes[:, 1] + boxes[:, 3]), 0, h).astype(int)
        np.add.at(diff, (y0, x0), 1)
        np.add.at(diff, (y0, x1), -1)
        np.add.at(diff, (y1, x0), -1)
        np.add.at(diff, (y1, x1), 1)
    count = diff.cumsum(0).cumsum(1)[:h, :w]
    if blur_sigma > 0:
        count = cv2.GaussianBlur(count, (0, 0), sigmaX=blur_sigma, sigmaY=blur_sigma, borderType=cv2.BORDER_REPLICATE)
    lo, hi = float(count.min()), float(count.max())
    if hi - lo <= 1e-12:
        return np.ones((h, w), np.float32)
    return ((count - lo) / (hi - lo)).astype(np.float32)


def valid_boxes(boxes: np.ndarray) -> bool:
    """Whether a cached array can be Selective Search boxes: ``(N, 4)``, finite, not negative in size."""
    return boxes.ndim == 2 and boxes.shape[1] == 4 and bool(np.isfinite(boxes).all()) and bool((boxes[:, 2:] >= 0).all())


def selective_search_map(
    img: np.ndarray,
    cfg: SelectiveSearchConfig | None = None,
    blur_sigma: float = 0.0,
    cache: bool | Path = True,
) -> np.ndarray:
    """The heat map of an image; ``cache``: True (default folder), a folder, or False."""
    cfg = cfg or SelectiveSearchConfig()
    if cache is False:
        boxes = selective_search_boxes(img, cfg)
    else:
        store = ArrayCache("selsearch", cfg.as_dict(), root=None if cache is True else Path(cache), valid=valid_boxes)
        boxes = store.get_or_compute(img, lambda im: selective_search_boxes(im, cfg))
    return density_map(boxes, img.shape[:2], blur_sigma)
