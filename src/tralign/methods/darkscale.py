"""A coarser network scale for dark pairs: the modifier ``+darkscale`` for learned feature aligners
(``grief-xfeat:scale=0.5+darkscale:scale=0.3,dark=0.14``).

A dark, high-gain image (night with a torch) holds a few photons per pixel outside the lit spot;
its shot noise, blurred by the optics into blotches, is what a detector at full or half resolution
finds there. Running the network on a smaller copy (area averaging: each network pixel is the mean
of ``(1/scale)^2`` image pixels) averages that noise down and keeps the large structures, at the
price of detail a well-exposed image would have kept. So the scale is chosen per *pair*:

``prepare`` runs the wrapped aligner at its own scale and again at ``scale``, and measures the
image's *dark share*: the fraction of pixels of the grey image at or below ``level`` grey levels
(default 2 of 255). ``compare`` matches the coarse features of both images when the map's or the
live image's dark share is at least ``dark``, and the aligner's own features otherwise. A
well-exposed image has (almost) no pixel that dark (Michigan's clean images: at most 0.6 %), so
there the result is exactly the wrapped aligner's (tested), but backlit daytime views (black tree
crowns under a white sky) can reach a dark share of 25 %. The defaults are Michigan's choice
(``scale`` and ``dark`` by the rule of docs/night.md, "A coarser XFeat scale at night"); measured
on Stromovka they *lose* at night (26.7 -> 41.6 % failures for ``grief-xfeat:scale=0.5``), so no
default method uses this modifier: it is kept to reproduce that result and for data of one's own.

Keypoints are mapped back to pixels of the images as given at either scale, so the shift keeps
tralign's convention: ``x_live - x_map`` in pixels of the images as given.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np


def dark_share(gray: np.ndarray, level: float) -> float:
    """Fraction of the pixels of a grey image at or below ``level`` grey levels."""
    import numpy as np  # not at import: ``tralign list`` loads every method module (tests/test_cli.py)

    return float(np.count_nonzero(gray <= level)) / max(1, gray.size)


@dataclass
class DarkScaled:
    """One image prepared at the aligner's own scale and at the coarse one, with its dark share."""

    own: Any
    coarse: Any
    share: float


class DarkScaleAligner(Aligner):
    """A learned feature aligner that matches a pair at a coarser scale when either image is dark."""

    def __init__(self, inner: Aligner, scale: float = 0.3, dark: float = 0.14, level: float = 2.0):
        from tralign.methods.features.learned import LearnedFeatureAligner  # engines load with a method

        if not isinstance(inner, LearnedFeatureAligner):
            raise ConfigError(f"+darkscale needs a learned feature aligner (grief-xfeat, ...), not {inner.name!r}")
        if not 0.05 <= scale <= 4 or not 0 < dark <= 1 or not 0 <= level < 255:
            raise ConfigError(
                f"+darkscale: scale must be in [0.05, 4], dark in (0, 1], level in [0, 255); not {scale}, {dark}, {level}"
            )
        self.inner = inner
        self.scale, self.dark, self.level = float(scale), float(dark), float(level)
        # the same aligner on a smaller copy of the image; only its prepare is used
        self.coarse = copy.copy(inner)
        self.coarse.options = replace(inner.options, scale=self.scale)
        self.color = inner.color
        self.name = f"{inner.name}+darkscale"

    def config(self) -> dict[str, Any]:
        return {
            "class": "DarkScaleAligner",
            "inner": self.inner.config(),
            "scale": self.scale,
            "dark": self.dark,
            "level": self.level,
        }

    def prepare(self, img: np.ndarray) -> DarkScaled:
        share = dark_share(to_gray(img), self.level)
        return DarkScaled(self.inner.prepare(img), self.coarse.prepare(img), share)

    def compare(self, map_prepared: DarkScaled, live_prepared: DarkScaled) -> Estimate:
        dark = max(map_prepared.share, live_prepared.share) >= self.dark
        a, b = (map_prepared.coarse, live_prepared.coarse) if dark else (map_prepared.own, live_prepared.own)
        est = self.inner.compare(a, b)
        est.info = {**(est.info or {}), "darkscale": self.scale if dark else None}
        return est


def darkscale_modifier(aligner: Aligner, scale: float = 0.3, dark: float = 0.14, level: float = 2.0) -> Aligner:
    """Match a pair at ``scale`` when its map or live image has >= ``dark`` of its pixels at <= ``level`` grey levels."""
    return DarkScaleAligner(aligner, scale=scale, dark=dark, level=level)


MODIFIERS.register("darkscale", darkscale_modifier)
