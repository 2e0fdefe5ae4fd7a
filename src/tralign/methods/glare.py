"""Veiling glare removed before detection: the modifier ``+deglare`` for any aligner
(``grief-xfeat:scale=0.5+deglare``, ``snn-xfeat+deglare:mask=true``; inside a fusion
``fuse:members=grief-xfeat:scale=0.5&deglare|...``).

What glare does to an image (``tralign.images.conditions.glare``, and a camera facing a low sun):
the scene is over-exposed (highlights clip) and light scattered in the lens adds a *veil*, a smooth
field of light that is brightest around the source and never zero (a floor over the whole frame).
In linear light the unclipped pixels are ``k L + v(x)``: the scene ``L`` times an exposure gain
plus the veil. Gamma encoding then squeezes the scene's contrast wherever the veil is bright, and
the clipped pixels carry no scene at all. The veil is additive and of low spatial frequency, so it
can be estimated as the image's *lower envelope* (dark-channel style: every large window of a
natural scene holds something dark — a shadow, a trunk, a gap in the leaves — and under glare
even that is lifted by the veil) and subtracted; what is left is ``k L``, the scene with its own
tone curve up to a gain (in encoded values a constant factor), which the detectors and the
descriptors' normalisation do not mind.

``+deglare`` does that, in linear light (values decoded with gamma 2.2):

1. the image reduced by 4 (area averaging), its clipped pixels (``>= sat`` grey levels) treated as
   unknown; the lower envelope is the minimum over windows of ``window`` x the image width
   (default 1/8), then smoothed (normalised Gaussian blur, clipped windows filled from their
   neighbours) and enlarged: the veil estimate ``v``;
2. the **gate**: the veil is removed only when the image's *floor* — the 1st percentile of the
   reduced linear image — is at least ``floor`` (default 0.005 of white; see below). A clean,
   well-exposed image has black somewhere in it (floor 0-0.005 on every clean image of both data
   sets) and is returned unchanged, byte for byte; an image under veiling glare has no black left
   (floor >= 0.015 at glare severity 0.3), and nor has a foggy one (the airlight is an additive veil
   too, floor 0.24-0.48 at fog 0.9), so fog is de-veiled as well unless ``clipped=C`` also asks for
   at least ``C`` of the pixels to be clipped (a veil that lifts the floor comes from a source above
   white, which clips; fog's airlight does not). A dark night image (floor 0) is returned unchanged;
3. ``out = (lin - v) / max(lin - v)`` re-encoded: the clipped pixels keep the smallest value
   consistent with them, ``1 - v``, so no edge is drawn along the clip boundary.

With ``mask=true`` the clipped pixels also leave the matching: keypoints within ``radius`` px of a
clipped pixel are dropped (the aligner detects ``oversample`` times as many and keeps its
``n_features`` strongest of the rest: clip contours are level sets of scene + veil, edges the map
image does not have), and on a dense Siamese aligner the correlation is masked to positions away
from clipping in both images (:func:`tralign.methods.exposure.masked_dense_logits`). The mask
follows the same gate, so an ungated image is matched exactly as by the plain aligner.

``floor`` was fixed by a rule before any aligner was run with the modifier: the largest floor
over the *clean* images of the tuning set (so the modifier is a no-op on every clean image it was
tuned on), rounded up to 0.001 — Michigan 0.005, Stromovka 0.004 (docs/glare.md). ``window``
(1/8 of the width: larger than a tree or a window, smaller than the veil's 18-30 %-of-diagonal
radius) and ``sat`` (250: JPEG ringing spreads a clipped 255 by a few levels) were set a priori.

Measured leave-one-data-set-out in docs/glare.md: under glare it lowers the Siamese aligner's and
STAR/BRIEF's failures on Stromovka and on all 330 Michigan pairs (not on the 60-pair sample), the
XFeat votes' only on Stromovka; ``mask=true`` loses everywhere.

Pixel values change, positions never: the shift keeps tralign's convention, ``x_live - x_map``
in pixels of the images as given.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.exposure import LitAligner, LitSNNAligner, MaskedDense
from tralign.methods.masked import sample_map
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np

    from tralign.methods.features.keypoints import Features

GAMMA = 2.2
REDUCE = 4  # the veil is smooth: estimated on the image reduced by 4


@functools.cache
def _decode() -> np.ndarray:
    """Grey level -> linear light, a 256-entry table (numpy loads with the first image, not with ``tralign list``)."""
    import numpy as np

    return ((np.arange(256, dtype=np.float64) / 255.0) ** GAMMA).astype(np.float32)


def _encode(linear: np.ndarray) -> np.ndarray:
    """Linear light -> grey levels (uint8), clipped to [0, 1] first: the inverse of :func:`_decode`'s table."""
    import numpy as np

    return np.clip(np.rint(255.0 * np.clip(linear, 0.0, 1.0) ** (1.0 / GAMMA)), 0, 255).astype(np.uint8)


def _reduced(gray: np.ndarray, sat: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear image reduced by :data:`REDUCE` (area averaging), and the share of clipped pixels in each cell."""
    import cv2
    import numpy as np

    h, w = gray.shape
    size = (max(1, w // REDUCE), max(1, h // REDUCE))
    lin = cv2.resize(cv2.LUT(gray, _decode()), size, interpolation=cv2.INTER_AREA)  # cv2.LUT: the same values, 8x faster
    clipped = cv2.resize((gray >= sat).astype(np.float32), size, interpolation=cv2.INTER_AREA)
    return lin, clipped


def glare_floor(gray: np.ndarray, sat: float = 250.0) -> float:
    """The image's floor: the 1st percentile of its linear values (reduced by 4, clipped cells left out), units of white.

    Every clean image of both data sets has a floor below 0.005; veiling glare and fog lift it (>= 0.015)."""
    import numpy as np

    lin, clipped = _reduced(_gray_uint8(gray), sat)
    usable = lin[clipped < 0.5]
    return float(np.percentile(usable, 1)) if usable.size else 1.0


def veil(gray: np.ndarray, window: float = 0.125, sat: float = 250.0) -> np.ndarray:
    """The veil ``v`` (linear, units of white, full size): the smoothed lower envelope of the unclipped pixels."""
    import cv2
    import numpy as np

    gray = _gray_uint8(gray)
    h, w = gray.shape
    lin, clipped = _reduced(gray, sat)
    usable = clipped < 0.5
    k = max(3, int(round(window * w / REDUCE)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    envelope = cv2.erode(np.where(usable, lin, np.float32(2.0)).astype(np.float32), kernel, borderType=cv2.BORDER_REPLICATE)
    known = (envelope <= 1.0).astype(np.float32)  # a window of clipped cells only tells nothing
    sigma = k / 2.0
    num = cv2.GaussianBlur(envelope * known, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    den = cv2.GaussianBlur(known, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    small = np.where(den > 1e-3, num / np.maximum(den, 1e-3), 0.0).astype(np.float32)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _gray_uint8(img: np.ndarray) -> np.ndarray:
    import numpy as np

    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ConfigError(f"+deglare takes uint8 grayscale or BGR images, not {img.dtype} with shape {img.shape}")
    return to_gray(img)


def passes_gate(gray: np.ndarray, floor: float, sat: float = 250.0, clipped: float = 0.0) -> bool:
    """Whether ``+deglare`` acts on an image: its floor is >= ``floor`` and at least ``clipped`` of its pixels are >= ``sat``."""
    import numpy as np

    gray = _gray_uint8(gray)
    if clipped > 0 and float(np.mean(gray >= sat)) < clipped:
        return False
    return glare_floor(gray, sat) >= floor


def deglare_image(
    img: np.ndarray, window: float = 0.125, floor: float = 0.005, sat: float = 250.0, clipped: float = 0.0
) -> np.ndarray:
    """``img`` with its veil subtracted in linear light (grey or BGR, uint8), or ``img`` itself when it does not pass the gate
    (:func:`passes_gate`).

    The veil is spectrally neutral, so a colour image loses the same ``v`` in each channel."""
    import numpy as np

    gray = _gray_uint8(img)
    if not passes_gate(gray, floor, sat, clipped):
        return img
    v = veil(gray, window, sat)
    lin = _decode()[img]
    d = np.clip(lin - (v[..., None] if img.ndim == 3 else v), 0.0, None)
    d /= max(float(d.max()), 1e-6)
    return _encode(d)  # d is in [0, 1] already


def near_clipped(gray: np.ndarray, radius: float, sat: float) -> np.ndarray:
    """Boolean map of the pixels within ``radius`` px of a clipped one (``>= sat``)."""
    import cv2
    import numpy as np

    clipped = (gray >= sat).astype(np.uint8)
    r = max(0, int(round(radius)))
    if r == 0:
        return clipped.astype(bool)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(clipped, disc).astype(bool)


class _Params:
    def __init__(self, window: float, floor: float, sat: float, radius: float, clipped: float) -> None:
        if not 0 < window <= 1 or not 0 <= floor < 1 or not 0 < sat <= 255 or radius < 0 or not 0 <= clipped <= 1:
            raise ConfigError(
                "+deglare: window in (0, 1], floor in [0, 1), sat in (0, 255], radius >= 0, clipped in [0, 1];"
                f" not {window}, {floor}, {sat}, {radius}, {clipped}"
            )
        self.window, self.floor, self.sat = float(window), float(floor), float(sat)
        self.radius, self.clipped = float(radius), float(clipped)

    def gated(self, img: np.ndarray) -> bool:
        return passes_gate(img, self.floor, self.sat, self.clipped)

    def apply(self, img: np.ndarray) -> np.ndarray:
        return deglare_image(img, self.window, self.floor, self.sat, self.clipped)

    def config(self) -> dict[str, Any]:
        return {"window": self.window, "floor": self.floor, "sat": self.sat, "clipped": self.clipped}


class DeglareAligner(Aligner):
    """Any aligner whose images have their veiling glare removed (pixel values only) before ``prepare``."""

    def __init__(self, inner: Aligner, params: _Params) -> None:
        self.inner, self.params = inner, params
        self.color = inner.color
        self.name = f"{inner.name}+deglare"

    def config(self) -> dict[str, Any]:
        return {"class": "DeglareAligner", "inner": self.inner.config(), **self.params.config()}

    def prepare(self, img: np.ndarray) -> Any:
        return self.inner.prepare(self.params.apply(img))

    def compare(self, map_prepared: Any, live_prepared: Any) -> Estimate:
        return self.inner.compare(map_prepared, live_prepared)


class DeglareMaskedAligner(LitAligner):
    """A feature aligner on de-veiled images whose ``n_features`` are the strongest keypoints away from clipping."""

    def __init__(self, inner: Aligner, params: _Params, oversample: int = 4) -> None:
        super().__init__(inner, oversample=oversample)
        self.params = params
        self.name = f"{inner.name}+deglare"

    def config(self) -> dict[str, Any]:
        return {
            "class": "DeglareMaskedAligner",
            "inner": self.inner.config(),
            **self.params.config(),
            "radius": self.params.radius,
            "oversample": self.oversample,
        }

    def prepare(self, img: np.ndarray) -> Features:
        import numpy as np

        if not self.params.gated(img):
            return self.inner.prepare(img)
        feats = self.wide.prepare(self.params.apply(img))
        bad = sample_map(near_clipped(_gray_uint8(img), self.params.radius, self.params.sat).astype(np.float32), feats.xy)
        keep = np.flatnonzero(bad < 0.5)[: self.inner.feature_config.n_features]
        return feats.subset(keep)


class DeglareMaskedSNNAligner(LitSNNAligner):
    """A dense Siamese aligner on de-veiled images whose correlation skips positions near clipping in either image."""

    def __init__(self, inner: Aligner, params: _Params, min_share: float = 0.1) -> None:
        super().__init__(inner, min_share=min_share)
        self.params = params
        self.name = f"{inner.name}+deglare"

    def config(self) -> dict[str, Any]:
        return {
            "class": "DeglareMaskedSNNAligner",
            "inner": self.inner.config(),
            **self.params.config(),
            "radius": self.params.radius,
            "min_share": self.min_share,
        }

    def prepare(self, img: np.ndarray) -> MaskedDense:
        import cv2
        import numpy as np
        import torch

        gated = self.params.gated(img)
        dense = self.inner.prepare(self.params.apply(img) if gated else img)
        if dense.feats is None:  # too narrow for a window: compare says so
            return MaskedDense(dense, None)
        h, w = dense.feats.shape[-2:]
        if not gated:
            return MaskedDense(dense, torch.ones((h, w), dtype=torch.float32))
        clear = (~near_clipped(_gray_uint8(img), self.params.radius, self.params.sat)).astype(np.float32)
        share = cv2.resize(clear, (w, h), interpolation=cv2.INTER_AREA)
        return MaskedDense(dense, torch.from_numpy((share >= 0.5).astype(np.float32)))


def deglare_modifier(
    aligner: Aligner,
    window: float = 0.125,
    floor: float = 0.005,
    sat: float = 250.0,
    mask: bool = False,
    radius: float = 4.0,
    clipped: float = 0.0,
) -> Aligner:
    """Veiling glare (and fog's airlight) subtracted in linear light when the image has no black left (floor >= 0.005)."""
    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.snn import SNNAligner

    params = _Params(window, floor, sat, radius, clipped)
    if not mask:
        return DeglareAligner(aligner, params)
    if isinstance(aligner, SNNAligner):
        return DeglareMaskedSNNAligner(aligner, params)
    if isinstance(aligner, FeatureAligner):
        return DeglareMaskedAligner(aligner, params)
    raise ConfigError(f"+deglare:mask=true needs a feature or dense Siamese aligner, not {aligner.name!r}")


MODIFIERS.register("deglare", deglare_modifier)
