"""Gradient-based sky detection (Shen & Wang, "Sky region detection in a single image for
autonomous ground robot navigation", IJARS 2013), the detector the thesis cites in §3.2.2.

The algorithm, per image:

1. grayscale, Sobel gradient magnitude ``g``;
2. for each gradient threshold ``t`` in ``linspace(t_min, t_max, n_thresholds)`` the
   *sky-border position function* ``b_t(x)`` is the first row of column ``x`` whose
   gradient exceeds ``t`` (the image height when none does): rows above it are sky;
3. the border with the highest energy
   ``J = 1 / (gamma |S_s| + |S_g| + gamma |l_s| + |l_g|)`` wins, where ``S_s``/``S_g``
   are the covariance matrices of the pixel values (BGR, or gray for 1-channel input)
   above/below the border and ``l`` their largest eigenvalues: the best border splits
   the image into two internally uniform parts, the sky being weighted more;
4. the image has *no sky* when the border is too close to the top on average
   (mean < ``H * no_sky_frac``), or close to the top and zig-zagging (mean <
   ``H * zigzag_frac`` and mean absolute difference of adjacent positions >
   ``zigzag_diff``), or — a check of ours, not the paper's — when the region above the
   border is not smoother than the ground (mean gradient ratio > ``max_texture_ratio``);
5. *partial sky* (the border jumps by more than ``H * partial_jump_frac`` rows between
   neighbouring columns, e.g. a building filling some columns) is refined: the pixels
   above the border are split in two clusters by k-means, the larger cluster is
   the true sky, and each column's border moves up to its first pixel that is closer (in
   Mahalanobis distance) to the ground than to the true sky.

The detector runs on a copy ``work_width`` pixels wide (512 by default) and its border is
scaled back, which keeps it at tens of ms per image; the thresholds are in gradient units
of that copy. The energy of every threshold is computed from per-column cumulative sums, so all
``n_thresholds`` borders cost one pass over the image.
The output mask is ``1`` for the rest of the image and ``0`` for sky; it is deterministic
(k-means is seeded from fixed percentiles, no random state).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from tralign.errors import ConfigError


@dataclass(frozen=True)
class SkyConfig:
    """Parameters of the detector; defaults are Shen & Wang's (thresholds 5..600 in 5s)."""

    t_min: float = 5.0
    t_max: float = 600.0
    n_thresholds: int = 120
    gamma: float = 2.0
    no_sky_frac: float = 1 / 30
    zigzag_frac: float = 1 / 4
    zigzag_diff: float = 5.0
    partial_jump_frac: float = 1 / 3
    refine: bool = True
    #: the detector runs on a copy this wide (None or 0: full size); the border is scaled back
    work_width: int | None = 512
    #: borders leaving less than this share of the image to the sky or to the ground are
    #: not candidates: a few pixels have almost no covariance, so their energy is spuriously high
    min_region_frac: float = 0.01
    #: the sky's mean gradient must be below this share of the ground's (not in the paper:
    #: without it a fully textured image splits at an arbitrary row into "sky" and ground)
    max_texture_ratio: float = 0.5
    #: a refined column with fewer sky rows than this has no sky
    min_sky_rows: int = 2

    def __post_init__(self) -> None:
        if not 0 <= self.t_min < self.t_max or self.n_thresholds < 2:
            raise ConfigError("sky: need 0 <= t_min < t_max and n_thresholds >= 2")
        if self.gamma <= 0:
            raise ConfigError("sky: gamma must be > 0")
        # A negative width reached cv2.resize as an assertion; one column is below what
        # detect_sky itself accepts (2) and marked half of an image without sky as sky.
        if self.work_width is not None and (self.work_width < 0 or self.work_width == 1):
            raise ConfigError(f"sky: work_width must be 0 (full size) or at least 2 px, not {self.work_width}")

    def as_dict(self) -> dict[str, float | int | bool]:
        return asdict(self)


@dataclass
class SkyResult:
    """``mask``: uint8 (H, W), 0 = sky, 1 = rest. ``border``: sky rows per column (0 = none)."""

    mask: np.ndarray
    border: np.ndarray
    has_sky: bool
    threshold: float | None
    reason: str = ""
    refined: bool = False

    @property
    def sky_fraction(self) -> float:
        return float(1.0 - self.mask.mean()) if self.mask.size else 0.0


def gradient_magnitude(img: np.ndarray) -> np.ndarray:
    gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    return cv2.magnitude(gx, gy)


def _borders(grad: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """``(T, W)`` first row of each column whose gradient exceeds each threshold."""
    h, w = grad.shape
    # The running maximum down a column is sorted, so "first row above t" is a binary
    # search; offsetting each column by a large constant does all columns in one call.
    running = np.maximum.accumulate(grad.astype(np.float64), axis=0)
    big = float(max(running.max(), thresholds.max())) + 1.0
    offsets = big * np.arange(w)
    flat = (running.T + offsets[:, None]).ravel()
    queries = thresholds[:, None] + offsets[None, :]
    pos = np.searchsorted(flat, queries.ravel(), side="right").reshape(len(thresholds), w)
    return pos - (h * np.arange(w))[None, :]


def _region_stats(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column cumulative sums ``(H+1, W, C)`` and ``(H+1, W, C, C)`` of values and products."""
    h, w, c = values.shape
    s1 = np.zeros((h + 1, w, c))
    s1[1:] = np.cumsum(values, axis=0)
    prods = values[:, :, :, None] * values[:, :, None, :]
    s2 = np.zeros((h + 1, w, c, c))
    s2[1:] = np.cumsum(prods, axis=0)
    return s1, s2


def _cov_terms(n: np.ndarray, s1: np.ndarray, s2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    safe = np.maximum(n, 1)[:, None]
    mean = s1 / safe
    cov = s2 / safe[:, :, None] - mean[:, :, None] * mean[:, None, :]
    det = np.abs(np.linalg.det(cov))
    top = np.abs(np.linalg.eigvalsh(cov)[:, -1])
    return det, top, mean


def _energies(values: np.ndarray, borders: np.ndarray, gamma: float, min_region: float = 2) -> np.ndarray:
    h, w, _ = values.shape
    s1, s2 = _region_stats(values)
    cols = np.arange(w)[None, :]
    sky1 = s1[borders, cols].sum(axis=1)  # (T, C)
    sky2 = s2[borders, cols].sum(axis=1)
    all1, all2 = s1[h].sum(axis=0), s2[h].sum(axis=0)
    n_sky = borders.sum(axis=1).astype(np.float64)
    n_ground = h * w - n_sky
    det_s, top_s, _ = _cov_terms(n_sky, sky1, sky2)
    det_g, top_g, _ = _cov_terms(n_ground, all1[None] - sky1, all2[None] - sky2)
    energy = 1.0 / (gamma * det_s + det_g + gamma * top_s + top_g + 1e-9)
    # A border with (almost) no sky or no ground has no covariance to speak of.
    energy[(n_sky < min_region) | (n_ground < min_region)] = 0.0
    return energy


def _has_sky(border: np.ndarray, grad: np.ndarray, cfg: SkyConfig) -> tuple[bool, str]:
    h = grad.shape[0]
    mean = float(border.mean())
    zigzag = float(np.abs(np.diff(border)).mean()) if len(border) > 1 else 0.0
    if mean < h * cfg.no_sky_frac:
        return False, f"border too close to the top (mean row {mean:.1f} < {h * cfg.no_sky_frac:.1f})"
    if mean < h * cfg.zigzag_frac and zigzag > cfg.zigzag_diff:
        return False, f"border zig-zags near the top (mean row {mean:.1f}, mean |step| {zigzag:.1f})"
    sky = np.arange(h)[:, None] < border[None, :]
    if sky.all():
        return False, "no ground below the border"
    ratio = float(grad[sky].mean() / max(float(grad[~sky].mean()), 1e-9))
    if ratio > cfg.max_texture_ratio:
        return False, f"the region above the border is textured like the ground (gradient ratio {ratio:.2f})"
    return True, ""


def _refine(values: np.ndarray, border: np.ndarray, cfg: SkyConfig) -> np.ndarray:
    h, _w, _c = values.shape
    rows = np.arange(h)[:, None]
    sky_px = rows < border[None, :]
    sky = values[sky_px]
    ground = values[~sky_px]
    if len(sky) < 4 or len(ground) < 4:
        return border
    # Deterministic k-means (k=2): seeded at the 10th/90th percentile of brightness.
    luma = sky.mean(axis=1)
    centres = np.stack([sky[luma <= np.percentile(luma, 10)].mean(0), sky[luma >= np.percentile(luma, 90)].mean(0)])
    for _ in range(20):
        labels = np.argmin(((sky[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        new = np.stack([sky[labels == k].mean(0) if np.any(labels == k) else centres[k] for k in range(2)])
        if np.allclose(new, centres):
            break
        centres = new
    # The true sky is the larger cluster: most of what the optimal border put above itself
    # is sky, and a misread building or tree is the minority. (Choosing the cluster farther
    # from the ground, or the more uniform one, picked dark foliage in gray images.)
    clusters = [sky[labels == k] for k in range(2)]
    true_sky = max(clusters, key=len)
    if len(true_sky) < 4:
        return border
    # Nearest mean, not Mahalanobis distance: the sky's covariance is so small that every
    # pixel but the sky's own looked like ground, and the scan then found no sky at all.
    s_mean, g_mean = true_sky.mean(0), ground.mean(0)
    is_ground = ((values - g_mean) ** 2).sum(-1) < ((values - s_mean) ** 2).sum(-1)
    # A vertical opening drops isolated misclassified pixels before the scan.
    is_ground = cv2.morphologyEx(is_ground.astype(np.uint8), cv2.MORPH_OPEN, np.ones((5, 1), np.uint8)).astype(bool)
    is_ground |= rows >= border[None, :]
    refined = np.argmax(is_ground, axis=0)
    refined[refined < cfg.min_sky_rows] = 0
    return np.minimum(refined, border)


def detect_sky(img: np.ndarray, cfg: SkyConfig | None = None) -> SkyResult:
    """Find the sky of a uint8 image (gray ``(H, W)`` or BGR ``(H, W, 3)``); see the module docstring."""
    cfg = cfg or SkyConfig()
    # The thresholds are gradients of 8-bit pixels: a float image in [0, 1] never exceeded
    # them and came back "no sky" without a word, uint16 exceeded all of them, and an
    # (H, W, 1) image was an OpenCV channel error.
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ConfigError(f"sky: expected a uint8 grayscale or BGR image, got {img.dtype} with shape {img.shape}")
    if img.shape[0] < 4 or img.shape[1] < 2:
        raise ConfigError(f"sky: expected an image of at least 4x2 pixels, got shape {img.shape}")
    full_h, full_w = img.shape[:2]
    if cfg.work_width and cfg.work_width < full_w:
        small_h = max(4, int(round(full_h * cfg.work_width / full_w)))
        small = cv2.resize(img, (cfg.work_width, small_h), interpolation=cv2.INTER_AREA)
        result = _detect(small, cfg)
        cols = np.minimum((np.arange(full_w) + 0.5) * cfg.work_width / full_w, cfg.work_width - 1).astype(int)
        border = np.round(result.border[cols] * full_h / small_h).astype(int)
        mask = (np.arange(full_h)[:, None] >= border[None, :]).astype(np.uint8)
        return SkyResult(mask, border, result.has_sky, result.threshold, result.reason, result.refined)
    return _detect(img, cfg)


def _detect(img: np.ndarray, cfg: SkyConfig) -> SkyResult:
    h, w = img.shape[:2]
    values = (img[:, :, None] if img.ndim == 2 else img).astype(np.float64)
    grad = gradient_magnitude(img)
    thresholds = np.linspace(cfg.t_min, cfg.t_max, cfg.n_thresholds)
    borders = _borders(grad, thresholds)
    energy = _energies(values, borders, cfg.gamma, max(2.0, cfg.min_region_frac * h * w))
    ones = np.ones((h, w), np.uint8)
    if not np.any(energy > 0):
        return SkyResult(ones, np.zeros(w, int), False, None, "no threshold splits the image into sky and ground")
    best = int(np.argmax(energy))
    border = borders[best].astype(int)
    has_sky, reason = _has_sky(border, grad, cfg)
    if not has_sky:
        return SkyResult(ones, np.zeros(w, int), False, float(thresholds[best]), reason)
    refined = False
    if cfg.refine and len(border) > 1 and np.abs(np.diff(border)).max() > h * cfg.partial_jump_frac:
        border, refined = _refine(values, border, cfg), True
        # What refinement leaves must pass the same test: a "sky" the clustering took apart
        # (a textured scene split at an arbitrary row) is no sky.
        has_sky, reason = _has_sky(border, grad, cfg)
        if not has_sky:
            return SkyResult(ones, np.zeros(w, int), False, float(thresholds[best]), "after refinement: " + reason, True)
    mask = (np.arange(h)[:, None] >= border[None, :]).astype(np.uint8)
    return SkyResult(mask, border, True, float(thresholds[best]), refined=refined)


def sky_mask(img: np.ndarray, cfg: SkyConfig | None = None) -> np.ndarray:
    """``float32`` map: 0 where the detector sees sky, 1 elsewhere (all ones without sky)."""
    return detect_sky(img, cfg).mask.astype(np.float32)
