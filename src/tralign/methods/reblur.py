"""Blur matching for motion blur: the modifier ``+reblur`` for any aligner (``grief-star-brief+reblur``,
``snn-xfeat+reblur:min_length=8``; inside a fusion ``fuse:members=grief-star-brief&reblur|...``).

A robot that turns or drives forward while the shutter is open blurs its live image along the
motion, mostly horizontally (``tralign.images.conditions.motion_blur`` renders that: a centred line
kernel of ``3 + 30 s`` px within +-10 degrees of horizontal, applied in linear light). Descriptors
computed on a blurred live image and a sharp map image then disagree. The classic remedy is to
blur the sharper image to match the other: a blurred map and a blurred live image see the same
edges again.

``+reblur`` does that pair by pair:

1. **the estimate**: in each image (grey, decoded to linear light with gamma 2.2, reduced by 2 by
   area averaging, re-encoded) the *anisotropy* ``a = log(E[gx^2] / E[gy^2])``, the log ratio of
   horizontal to vertical gradient energy. A horizontal blur lowers ``E[gx^2]`` much more than
   ``E[gy^2]``, so it lowers ``a``; what the scene itself contributes (tree trunks are vertical,
   the horizon horizontal) is the same in both images of a place and cancels in the comparison.
   If the map's ``a`` is larger, the length ``L`` of the horizontal box kernel that, applied to the
   map in linear light, makes the map's ``a`` equal the live image's is found by bisection on
   ``[0, max_length]`` (``a`` falls monotonically with ``L``); if the live image's is larger, the
   same for the live image. Brightness and isotropic changes (exposure, a gain, a Gaussian lens
   blur) scale both energies alike and do not move ``a``;
2. **the gate**: nothing is done when ``L < min_length`` px: then ``compare`` is the wrapped
   aligner's own on the images as given, bit for bit (an exact no-op; on a pair without relative
   blur the estimate is a few px, below ``min_length``: docs/reblur.md);
3. **the blur**: otherwise the sharper image is blurred, in linear light, by the centred
   horizontal box of length ``L`` (fractional ends, point-symmetric) and prepared again by the
   wrapped aligner; the pair is compared with that.

A point-symmetric kernel moves nothing, so the shift keeps tralign's convention: ``x_live - x_map``
in pixels of the images as given. ``Estimate.info["reblur"]`` says which image was blurred, by how
many px.

**Per pair, not per image.** Which image is blurred, and by how much, depends on both images, so
``prepare`` keeps only what is the image's own (the wrapped aligner's preparation of the image as
given, the image, its reduced copy and its anisotropy; cached per image like any preparation, and
the wrapped aligner's part shares the plain method's disk-cache entries) and the blurred image is
prepared inside ``compare``, for that pair alone: nothing made from one live image is kept for the
next. Its cost lands in the pair's ``compare_ms``: one more ``prepare`` of the wrapped aligner
when the gate opens.

Parameters: ``min_length`` (px, default 9) is set by a rule on each data set and reported on the other
(docs/reblur.md): the largest length estimated on the set's clean pairs, rounded up (Michigan 9, Stromovka 5);
the default is the larger, so that ``+reblur`` is an exact no-op on every clean pair of both sets;
``max_length`` (64 px, a sixteenth of a 1024-px image: beyond it nothing is left to match) and the
reduction by 2 are fixed a priori.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.glare import GAMMA, _decode, _encode  # the same gamma-2.2 table as +deglare's and +flat's
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np

REDUCE = 2  # the estimate is made on the images reduced by 2: half the noise, a quarter of the pixels
BORDER = 4  # px of the reduced image left out of the gradient energies (the blur's reflected border)
TOLERANCE = 0.25  # px: the bisection stops when the length is known to within this


def _check(img: np.ndarray) -> None:
    import numpy as np

    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ConfigError(f"+reblur takes uint8 grayscale or BGR images, not {img.dtype} with shape {img.shape}")


def box_kernel(length: float) -> np.ndarray:
    """The centred horizontal box of ``length`` px as a ``(1, k)`` kernel, k odd: weight of tap ``j`` = the overlap of
    ``[j - 1/2, j + 1/2]`` with ``[-L/2, L/2]``, normalised; point-symmetric, so it moves nothing. ``length <= 1``: identity."""
    import numpy as np

    length = max(1.0, float(length))
    half = int(np.ceil((length - 1) / 2))
    taps = np.arange(-half, half + 1, dtype=np.float64)
    w = np.clip(np.minimum(taps + 0.5, length / 2) - np.maximum(taps - 0.5, -length / 2), 0.0, None)
    return (w / w.sum()).astype(np.float32)[None, :]


def blur_linear(lin: np.ndarray, length: float) -> np.ndarray:
    """A linear-light image (float32) blurred horizontally by the box of ``length`` px."""
    import cv2

    if length <= 1.0:
        return lin
    return cv2.filter2D(lin, -1, box_kernel(length), borderType=cv2.BORDER_REFLECT)


def horizontal_blur(img: np.ndarray, length: float) -> np.ndarray:
    """``img`` (uint8, grey or BGR) blurred horizontally by ``length`` px in linear light (gamma 2.2), re-encoded;
    ``img`` itself when ``length <= 1``."""

    _check(img)
    if length <= 1.0:
        return img
    out = blur_linear(_decode()[img], length)
    return _encode(out)


def reduced_linear(img: np.ndarray) -> np.ndarray:
    """The grey image in linear light reduced by :data:`REDUCE` (area averaging), float32."""
    import cv2

    _check(img)
    gray = to_gray(img)
    h, w = gray.shape
    return cv2.resize(_decode()[gray], (max(1, w // REDUCE), max(1, h // REDUCE)), interpolation=cv2.INTER_AREA)


def anisotropy(lin_small: np.ndarray) -> float:
    """``log(E[gx^2] / E[gy^2])`` of a reduced linear image, gradients taken on its gamma-encoded values (what the
    detectors see), a border of :data:`BORDER` px left out. 0 for an image without gradients."""
    import numpy as np

    enc = np.clip(lin_small, 0.0, 1.0) ** (1.0 / GAMMA)
    b = BORDER
    core = enc[b : enc.shape[0] - b, b : enc.shape[1] - b] if min(enc.shape) > 2 * b + 2 else enc
    gx = float(np.mean(np.square(np.diff(core, axis=1))))
    gy = float(np.mean(np.square(np.diff(core, axis=0))))
    if gx <= 0 or gy <= 0:
        return 0.0
    return float(np.log(gx / gy))


def match_length(sharp_small: np.ndarray, target: float, max_length: float, own: float | None = None) -> float:
    """The length (px of the full-size image) of the horizontal box that brings the anisotropy of ``sharp_small`` (a
    reduced linear image; ``own``: its anisotropy, when known) down to ``target``; ``max_length`` when even that is not
    enough, 0 when none is needed."""
    if (anisotropy(sharp_small) if own is None else own) <= target:
        return 0.0
    if anisotropy(blur_linear(sharp_small, max_length / REDUCE)) > target:
        return float(max_length)
    lo, hi = 0.0, float(max_length)
    while hi - lo > TOLERANCE:
        mid = (lo + hi) / 2
        if anisotropy(blur_linear(sharp_small, mid / REDUCE)) > target:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


@dataclass
class ReblurPrepared:
    """One image's part: the wrapped aligner's preparation of it as given, the image, its reduced linear copy and its
    anisotropy. Nothing here depends on the other image of a pair."""

    inner: Any
    image: np.ndarray
    small: np.ndarray
    anisotropy: float


def relative_blur(
    map_small: np.ndarray,
    live_small: np.ndarray,
    max_length: float = 64.0,
    anisotropies: tuple[float, float] | None = None,
) -> tuple[str | None, float]:
    """Which image is the sharper (``"map"``, ``"live"`` or None) and the horizontal box length (px) that, applied to it,
    matches the other image's anisotropy (reduced linear images of :func:`reduced_linear`; ``anisotropies``: theirs,
    when already computed)."""
    a_map, a_live = anisotropies if anisotropies is not None else (anisotropy(map_small), anisotropy(live_small))
    if a_map > a_live:
        return "map", match_length(map_small, a_live, max_length, own=a_map)
    if a_live > a_map:
        return "live", match_length(live_small, a_map, max_length, own=a_live)
    return None, 0.0


class ReblurAligner(Aligner):
    """Any aligner whose sharper image of a pair is blurred horizontally to match the other's blur (module docstring)."""

    def __init__(self, inner: Aligner, min_length: float = 9.0, max_length: float = 64.0) -> None:
        if not 0 <= min_length <= max_length or not 1 < max_length <= 1024:
            raise ConfigError(f"+reblur: 0 <= min_length <= max_length, 1 < max_length <= 1024; not {min_length}, {max_length}")
        self.inner = inner
        self.min_length, self.max_length = float(min_length), float(max_length)
        self.color = inner.color
        self.name = f"{inner.name}+reblur"

    def config(self) -> dict[str, Any]:
        return {
            "class": "ReblurAligner",
            "inner": self.inner.config(),
            "min_length": self.min_length,
            "max_length": self.max_length,
        }

    def prepare(self, img: np.ndarray) -> ReblurPrepared:
        small = reduced_linear(img)
        return ReblurPrepared(self.inner.prepare(img), img, small, anisotropy(small))

    def decide(self, map_prep: ReblurPrepared, live_prep: ReblurPrepared) -> tuple[str | None, float]:
        """The image to blur (None: neither) and by how many px, for this pair."""
        pair = (map_prep.anisotropy, live_prep.anisotropy)
        side, length = relative_blur(map_prep.small, live_prep.small, self.max_length, anisotropies=pair)
        if side is None or length < self.min_length or length <= 1.0:
            return None, length
        return side, length

    def compare(self, map_prep: ReblurPrepared, live_prep: ReblurPrepared) -> Estimate:
        side, length = self.decide(map_prep, live_prep)
        a, b = map_prep.inner, live_prep.inner
        if side == "map":
            a = self.inner.prepare(horizontal_blur(map_prep.image, length))
        elif side == "live":
            b = self.inner.prepare(horizontal_blur(live_prep.image, length))
        est = self.inner.compare(a, b)
        est.info["reblur"] = {"side": side, "length": round(float(length), 2)}
        return est


def reblur_modifier(aligner: Aligner, min_length: float = 9.0, max_length: float = 64.0) -> ReblurAligner:
    """The sharper image of each pair blurred horizontally (in linear light) to match the other's blur, when >= min_length px."""
    return ReblurAligner(aligner, min_length=min_length, max_length=max_length)


MODIFIERS.register("reblur", reblur_modifier)
