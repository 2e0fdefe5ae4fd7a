"""Photometric normalisation before detection: modifiers ``+clahe``, ``+gamma`` and ``+denoise``
that wrap any aligner (``grief-star-brief+denoise``, ``snn-xfeat+gamma:target=0.4``) and, inside a
fusion, any member (``fuse:members=grief-star-brief&denoise|snn-xfeat``: ``&`` stands for ``+``
within a member).

Each modifier changes only pixel values, never positions, so the shift keeps tralign's
convention, ``x_live - x_map`` in pixels of the images as given. Both images of a pair go
through the same transform (the modifier cannot know which side an image is on), so every
modifier is designed to be a no-op, or nearly one, on a well-exposed, clean image and to act only
on what a dark or noisy image lacks:

* ``+gamma:target=T,below=B`` (auto-exposure): ``out = 255 (in / 255) ** g`` with ``g`` chosen so
  that the image's mean brightness becomes ``T`` (default 0.45, mid-grey); only images darker than
  ``B`` (default 0.2, about 2.5 stops under mid-grey, fixed a priori) are changed, so a
  well-exposed image is left as it is. ``max_gain`` bounds the exponent.
* ``+clahe:clip=C,tiles=N``: contrast-limited adaptive histogram equalisation (OpenCV's CLAHE,
  ``N x N`` tiles); only images whose mean brightness is in ``[above, below)`` are equalised
  (defaults 0 and 1: every image; ``below=0.2``: dark images only, ``above=0.6``: over-exposed ones).
* ``+denoise:method=M,strength=K``: the image's noise level ``sigma`` is *measured*
  (:func:`noise_sigma`, Immerkaer's Laplacian-difference estimate, in grey levels) and the image
  is smoothed only when ``sigma > floor`` (default 4 grey levels; the clean JPEG copies of the
  data sets measure 1-3), with a filter strength ``K sigma``: ``nlm`` (non-local means, ``h =
  K sigma``), ``bilateral`` (range sigma ``K sigma``, space sigma 2 px), ``gaussian`` (blur sigma
  ``K sigma / 8`` px, at most 4 px) or ``median`` (5 x 5). A clean image is therefore passed
  through unchanged.

Colour images (an inner aligner that loads colour) are transformed on their luminance and
returned in colour; a grey aligner gets grey, so a modifier never changes how the evaluation
renders a synthetic condition (that depends on whether the method loads colour).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from tralign.errors import ConfigError
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.types import Estimate

Transform = Callable[[np.ndarray], np.ndarray]


class PreprocessedAligner(Aligner):
    """Any aligner whose images are transformed (pixel values only) before ``prepare``."""

    def __init__(self, inner: Aligner, kind: str, transform: Transform, params: dict[str, Any], color: bool = False):
        self.inner = inner
        self.kind = kind
        self.transform = transform
        self.params = dict(params)
        self.color = bool(color) or inner.color
        self.name = f"{inner.name}+{kind}"

    def config(self) -> dict[str, Any]:
        return {"class": "PreprocessedAligner", "inner": self.inner.config(), "transform": self.kind, "params": self.params}

    def prepare(self, img: np.ndarray) -> Any:
        import cv2

        out = self.transform(img)
        if out.ndim == 3 and not self.inner.color:
            out = cv2.cvtColor(out, cv2.COLOR_BGR2GRAY)
        elif out.ndim == 2 and self.inner.color:
            out = cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
        return self.inner.prepare(out)

    def compare(self, map_prepared: Any, live_prepared: Any) -> Estimate:
        return self.inner.compare(map_prepared, live_prepared)


def on_luminance(fn: Transform) -> Transform:
    """Apply a grey-level transform to a grey image, or to the L channel of a BGR image."""

    def apply(img: np.ndarray) -> np.ndarray:
        import cv2

        if img.ndim == 2:
            return fn(img)
        lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB)
        lab[..., 0] = fn(np.ascontiguousarray(lab[..., 0]))
        return cv2.cvtColor(lab, cv2.COLOR_LAB2BGR)

    return apply


def noise_sigma(gray: np.ndarray) -> float:
    """Standard deviation of additive noise in grey levels (J. Immerkaer, "Fast noise variance
    estimation", CVIU 1996): the mean absolute response to a kernel that cancels locally linear
    image structure, ``sqrt(pi / 2) / (6 (W - 2) (H - 2)) sum |I * N|``. Texture adds to it, so a
    clean, detailed image measures 1-3 grey levels rather than 0."""
    import cv2

    if gray.ndim != 2 or min(gray.shape) < 3:
        raise ConfigError(f"noise_sigma needs a 2-D image of at least 3x3 pixels, not shape {gray.shape}")
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)
    response = cv2.filter2D(gray.astype(np.float32), -1, kernel)[1:-1, 1:-1]
    h, w = gray.shape
    return float(np.sqrt(np.pi / 2) / (6.0 * (w - 2) * (h - 2)) * np.abs(response).sum())


def _check_fraction(name: str, value: float) -> float:
    value = float(value)
    if not 0.0 < value <= 1.0:
        raise ConfigError(f"{name} must be in (0, 1], not {value}")
    return value


def gamma_transform(target: float = 0.45, below: float = 0.2, max_gain: float = 4.0) -> Transform:
    import cv2

    target = _check_fraction("gamma: target", target)
    below = _check_fraction("gamma: below", below)
    if max_gain < 1.0:
        raise ConfigError(f"gamma: max_gain must be >= 1, not {max_gain}")

    def fn(gray: np.ndarray) -> np.ndarray:
        mean = float(gray.mean()) / 255.0
        if mean <= 0.0 or mean >= below:
            return gray
        # mean ** g == target; the exponent is bounded both ways (1 / max_gain .. max_gain)
        g = float(np.clip(np.log(target) / np.log(mean), 1.0 / max_gain, max_gain))
        lut = np.clip(np.rint(255.0 * (np.arange(256) / 255.0) ** g), 0, 255).astype(np.uint8)
        return cv2.LUT(gray, lut)

    return on_luminance(fn)


def clahe_transform(clip: float = 2.0, tiles: int = 8, below: float = 1.0, above: float = 0.0) -> Transform:
    import cv2

    if clip <= 0 or tiles < 1:
        raise ConfigError(f"clahe: clip must be > 0 and tiles >= 1, not {clip}, {tiles}")
    below = _check_fraction("clahe: below", below)
    if not 0.0 <= above < below:
        raise ConfigError(f"clahe: above must be in [0, below), not {above}")

    def fn(gray: np.ndarray) -> np.ndarray:
        mean = float(gray.mean()) / 255.0
        if not above <= mean < below:
            return gray
        return cv2.createCLAHE(clipLimit=float(clip), tileGridSize=(int(tiles), int(tiles))).apply(gray)

    return on_luminance(fn)


DENOISERS = ("nlm", "bilateral", "gaussian", "median")


def denoise_transform(method: str = "nlm", strength: float = 1.0, floor: float = 4.0, sigma: float | None = None) -> Transform:
    import cv2

    if method not in DENOISERS:
        raise ConfigError(f"denoise: method must be one of {', '.join(DENOISERS)}, not {method!r}")
    if strength <= 0 or floor < 0:
        raise ConfigError(f"denoise: strength must be > 0 and floor >= 0, not {strength}, {floor}")

    def fn(gray: np.ndarray) -> np.ndarray:
        noise = noise_sigma(gray) if sigma is None else float(sigma)
        if noise <= floor:
            return gray
        k = float(strength) * noise
        if method == "nlm":
            return cv2.fastNlMeansDenoising(gray, None, h=k, templateWindowSize=7, searchWindowSize=21)
        if method == "bilateral":
            return cv2.bilateralFilter(gray, d=-1, sigmaColor=2.0 * k, sigmaSpace=2.0)
        if method == "gaussian":
            return cv2.GaussianBlur(gray, (0, 0), sigmaX=min(4.0, k / 8.0), borderType=cv2.BORDER_REFLECT)
        return cv2.medianBlur(gray, 5)

    return on_luminance(fn)


def gamma_modifier(aligner: Aligner, target: float = 0.45, below: float = 0.2, max_gain: float = 4.0) -> PreprocessedAligner:
    """Auto-exposure: a gamma curve that brings the mean brightness to target (0.45) for images darker than below (0.2)."""
    params = {"target": float(target), "below": float(below), "max_gain": float(max_gain)}
    return PreprocessedAligner(aligner, "gamma", gamma_transform(**params), params)


def clahe_modifier(
    aligner: Aligner, clip: float = 2.0, tiles: int = 8, below: float = 1.0, above: float = 0.0
) -> PreprocessedAligner:
    """CLAHE (clip limit 2, 8x8 tiles) before detection, on images whose mean brightness is in [above, below)."""
    params: dict[str, Any] = {"clip": float(clip), "tiles": int(tiles), "below": float(below)}
    if above:  # only when used: the configuration (and cache key) of the other spellings stays as it was
        params["above"] = float(above)
    transform = clahe_transform(float(clip), int(tiles), float(below), float(above))
    return PreprocessedAligner(aligner, "clahe", transform, params)


def denoise_modifier(
    aligner: Aligner, method: str = "nlm", strength: float = 1.0, floor: float = 4.0, sigma: float | None = None
) -> PreprocessedAligner:
    """Edge-preserving denoising with a strength set by the measured noise; no-op below 4 grey levels of noise."""
    params = {"method": str(method), "strength": float(strength), "floor": float(floor), "sigma": sigma}
    transform = denoise_transform(str(method), float(strength), float(floor), sigma)
    return PreprocessedAligner(aligner, "denoise", transform, params)


MODIFIERS.register("gamma", gamma_modifier)
MODIFIERS.register("clahe", clahe_modifier)
MODIFIERS.register("denoise", denoise_modifier)
