"""Flat-fielding: the modifier ``+flat`` for any aligner (``snn-xfeat+flat``, ``grief-star-brief+flat:window=0.25``).

A torch, a headlight or a low sun lights a scene unevenly: the synthetic night's beam falls to a quarter
of its peak within a fifth of the image's half-diagonal (``tralign.images.conditions.night``), and even
at severity 0.3 most of the frame lies outside it. A method that correlates whole images (the Siamese
aligner's dense feature correlation) then compares a bright centre and a dark rim in the live image with
an evenly lit map. ``+flat`` divides each image, in linear light (gamma 2.2), by its own large-scale
illumination (the grey image blurred by a Gaussian of ``window`` times the width, 1/8 by default, the
window ``+deglare`` uses for its veil; computed on the image reduced by 8) and scales it back to its mean,
so both images are evenly lit
before the wrapped aligner prepares them. Each image is flattened by itself (``prepare``), so it is
per image, cached like any preparation, and applied to the map and the live image alike.

It is not a no-op on a well-exposed image: a clean image loses its own large-scale shading too (a bright
sky over a dark ground is evened out), the same in both images of a pair; what that costs by day is
measured (docs/night.md, "Flat-fielding"). The noise of a dark rim is amplified with its signal.

Only pixel values change, never their positions: the shift keeps tralign's convention, ``x_live - x_map``
in pixels of the images as given.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.glare import GAMMA, _decode  # the same gamma-2.2 table as +deglare's

if TYPE_CHECKING:
    import numpy as np

REDUCE = 8  # the illumination is estimated on the image reduced by this (area averaging)


def flatten(img: np.ndarray, window: float = 0.125) -> np.ndarray:
    """``img`` (uint8, grey or BGR) divided in linear light by its illumination (its grey image blurred by a Gaussian
    of ``window`` times the width), scaled to its own mean, re-encoded; the same gain on every channel."""
    import cv2
    import numpy as np

    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise ConfigError(f"+flat takes uint8 grayscale or BGR images, not {img.dtype} with shape {img.shape}")
    gray = to_gray(img)
    lin = cv2.LUT(gray, _decode())
    # the illumination is smooth: blurred on a copy reduced by REDUCE and brought back, ~100x cheaper than at full size
    h, w = gray.shape
    small = cv2.resize(lin, (max(1, w // REDUCE), max(1, h // REDUCE)), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), window * w / REDUCE, borderType=cv2.BORDER_REFLECT)
    field = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    gain = float(lin.mean()) / np.maximum(field, 1e-4)
    out = np.clip(cv2.LUT(img, _decode()) * (gain[..., None] if img.ndim == 3 else gain), 0.0, 1.0)
    return np.clip(np.rint(255.0 * cv2.pow(out, 1.0 / GAMMA)), 0, 255).astype(np.uint8)


class FlatAligner(Aligner):
    """Any aligner whose images are flat-fielded before they are prepared (module docstring)."""

    def __init__(self, inner: Aligner, window: float = 0.125) -> None:
        if not 0 < window <= 1:
            raise ConfigError(f"+flat: window is a share of the width in (0, 1], not {window}")
        self.inner, self.window = inner, float(window)
        self.color = inner.color
        self.name = f"{inner.name}+flat"

    def config(self) -> dict[str, Any]:
        return {"class": "FlatAligner", "inner": self.inner.config(), "window": self.window}

    def prepare(self, img: np.ndarray) -> Any:
        return self.inner.prepare(flatten(img, self.window))

    def compare(self, map_prep: Any, live_prep: Any) -> Any:
        return self.inner.compare(map_prep, live_prep)


def flat_modifier(aligner: Aligner, window: float = 0.125) -> FlatAligner:
    """Both images divided by their own large-scale illumination (linear light, Gaussian of ``window`` x width)."""
    return FlatAligner(aligner, window=window)


MODIFIERS.register("flat", flat_modifier)
