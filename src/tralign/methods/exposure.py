"""Keypoint selection that knows where the light is: the modifier ``+lit`` for any feature aligner
(classic or learned: ``grief-star-brief+lit``, ``grief-xfeat:scale=0.5+lit:level=12``).

In a dark, high-gain image (night with a torch, deep dusk) most of the frame holds a few photons
per pixel: the detector still returns keypoints there, on blobs of shot noise, and their matches
are at chance level (measured on Stromovka at night severity 0.9: 3.7 % of STAR/BRIEF's matches
from regions darker than 16 grey levels are within 20 px of the truth, about the chance rate,
against 7-13 % in the lit part). Taking the ``n_features`` strongest keypoints of the whole image
spends most of the budget on that noise.

``+lit`` detects ``oversample`` times as many keypoints as the aligner keeps, drops those whose
*local exposure* — the grey image blurred with a Gaussian of ``sigma`` px (default 16), i.e.
the brightness of the surrounding patch — is below ``level`` grey levels (default 16 of 255),
and keeps the ``n_features`` strongest of the rest (by the detector's own response order). A
well-exposed image has no patch that dark except deep shadow, so there it changes (almost)
nothing; a dark image keeps its N strongest keypoints *where there is signal*. Matching and
voting are the wrapped aligner's own.

Keypoint positions are not changed, so the shift keeps tralign's convention: ``x_live - x_map``
in pixels of the images as given.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.features import FeatureAligner, Features
from tralign.methods.masked import sample_map
from tralign.types import Estimate


def local_exposure(gray: np.ndarray, sigma: float) -> np.ndarray:
    """Mean brightness of the patch around every pixel (Gaussian of ``sigma`` px), in grey levels."""
    return cv2.GaussianBlur(gray.astype(np.float32), (0, 0), sigmaX=float(sigma), borderType=cv2.BORDER_REFLECT)


class LitAligner(Aligner):
    """A feature aligner whose ``n_features`` are the strongest keypoints in exposed regions."""

    def __init__(self, inner: Aligner, level: float = 16.0, sigma: float = 16.0, oversample: int = 4):
        if not isinstance(inner, FeatureAligner):
            raise ConfigError(f"+lit needs a feature aligner (grief-star-brief, grief-xfeat, ...), not {inner.name!r}")
        if not 0 <= level < 255 or sigma <= 0 or oversample < 1:
            raise ConfigError(f"+lit: level must be in [0, 255), sigma > 0, oversample >= 1; not {level}, {sigma}, {oversample}")
        self.inner: FeatureAligner = inner
        self.level, self.sigma, self.oversample = float(level), float(sigma), int(oversample)
        cfg = inner.feature_config
        if cfg.native_limit:
            raise ConfigError("+lit ranks keypoints itself: it cannot keep ORB's native per-level quota (native_limit)")
        # the same aligner detecting more keypoints; only its prepare is used
        self.wide = copy.copy(inner)
        self.wide.feature_config = replace(cfg, n_features=cfg.n_features * self.oversample)
        self.color = inner.color
        self.name = f"{inner.name}+lit"

    def config(self) -> dict[str, Any]:
        return {
            "class": "LitAligner",
            "inner": self.inner.config(),
            "level": self.level,
            "sigma": self.sigma,
            "oversample": self.oversample,
        }

    def prepare(self, img: np.ndarray) -> Features:
        feats = self.wide.prepare(img)
        exposure = sample_map(local_exposure(to_gray(img), self.sigma), feats.xy)
        # feature aligners return their keypoints strongest first: keep that order
        keep = np.flatnonzero(exposure >= self.level)[: self.inner.feature_config.n_features]
        out = feats.subset(keep)
        out.extra = {**feats.extra, **({"kpts": feats.extra["kpts"][keep]} if "kpts" in feats.extra else {})}
        return out

    def compare(self, map_prepared: Features, live_prepared: Features) -> Estimate:
        return self.inner.compare(map_prepared, live_prepared)


def lit_modifier(aligner: Aligner, level: float = 16.0, sigma: float = 16.0, oversample: int = 4) -> LitAligner:
    """Keep the N strongest keypoints where the local exposure is at least level (16) grey levels."""
    return LitAligner(aligner, level=level, sigma=sigma, oversample=oversample)


MODIFIERS.register("lit", lit_modifier)
