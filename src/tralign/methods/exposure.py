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

On a Siamese aligner (``snn-xfeat+lit``) the same exposure map masks the dense correlation
instead: the similarity of the map's centre window with the live window at each shift is the mean
feature dot product over the positions exposed in *both* images (a masked, renormalised
correlation; :func:`masked_dense_logits`), so speckle no longer adds noise to every shift. With
no dark position the curve is exactly the aligner's own; fewer than ``min_share`` (10 %) of a
window's positions exposed give that shift similarity 0.

Keypoint positions are not changed, so the shift keeps tralign's convention: ``x_live - x_map``
in pixels of the images as given.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.masked import sample_map
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np

    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.features.keypoints import Features


def local_exposure(gray: np.ndarray, sigma: float) -> np.ndarray:
    """Mean brightness of the patch around every pixel (about a Gaussian of ``sigma`` px), in grey levels.

    Computed on a copy reduced by ``sigma / 4`` (area averaging) and blurred there, then enlarged:
    a smooth field needs no full-resolution blur (a 97-px kernel took ~100x longer)."""
    import cv2
    import numpy as np

    h, w = gray.shape[:2]
    factor = max(1.0, float(sigma) / 4.0)
    size = (max(1, round(w / factor)), max(1, round(h / factor)))
    small = cv2.resize(gray.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigmaX=float(sigma) / factor, borderType=cv2.BORDER_REFLECT)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


class LitAligner(Aligner):
    """A feature aligner whose ``n_features`` are the strongest keypoints in exposed regions."""

    def __init__(self, inner: Aligner, level: float = 16.0, sigma: float = 16.0, oversample: int = 4):
        from tralign.methods.features.aligner import FeatureAligner  # the engines load with a method, not with the registry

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
            "exposure": "area-reduced",
        }

    def prepare(self, img: np.ndarray) -> Features:
        import numpy as np

        feats = self.wide.prepare(img)
        exposure = sample_map(local_exposure(to_gray(img), self.sigma), feats.xy)
        # feature aligners return their keypoints strongest first: keep that order
        keep = np.flatnonzero(exposure >= self.level)[: self.inner.feature_config.n_features]
        return feats.subset(keep)

    def compare(self, map_prepared: Features, live_prepared: Features) -> Estimate:
        return self.inner.compare(map_prepared, live_prepared)


@dataclass
class MaskedDense:
    """A Siamese aligner's dense features of one image plus its exposure mask on the feature grid."""

    dense: Any  # tralign.methods.snn._Dense
    mask: Any  # torch.Tensor (h, w) float32 in {0, 1}, the feature grid

    @property
    def shape(self) -> tuple[int, int]:
        return self.dense.shape


def masked_dense_logits(
    model: Any,
    map_f: Any,
    live_f: Any,
    map_m: Any,
    live_m: Any,
    input_width: int,
    min_share: float,
    window_cols: int | None = None,
) -> Any:
    """Logits ``(K,)`` of the map's centre window (``window_cols`` feature columns; default the model's own) against
    the live image at every shift, from the mean dot product over the positions where both masks are 1, and the
    shifts in backbone-input px. Equal to ``SiameseModel.dense_logits`` when both masks are all ones."""
    import numpy as np
    import torch
    import torch.nn.functional as F

    n = model.window_cols() if window_cols is None else window_cols
    c0 = model.map_window_start(input_width, None if window_cols is None else n * model.stride) // model.stride
    _, channels, rows, cols = live_f.shape
    mm = map_m[None, None, :, c0 : c0 + n]
    weight = (map_f[..., c0 : c0 + n] * mm).reshape(1, channels * rows, n)
    num = F.conv1d((live_f * live_m[None, None]).reshape(1, channels * rows, cols), weight)[0, 0]
    den = F.conv1d(live_m.reshape(1, rows, cols), mm.reshape(1, rows, n))[0, 0]
    mean_dot = torch.where(den >= min_share * rows * n, num / den.clamp(min=1.0), torch.zeros_like(num))
    shifts = (np.arange(num.shape[-1]) - c0) * model.stride
    return model.logit_from_meandot(mean_dot), shifts.astype(np.float64)


class LitSNNAligner(Aligner):
    """A dense Siamese aligner whose correlation skips the positions that are dark in either image."""

    def __init__(self, inner: Aligner, level: float = 16.0, sigma: float = 16.0, min_share: float = 0.1):
        from tralign.methods.snn import SNNAligner

        if not isinstance(inner, SNNAligner) or inner.variant != "dense" or inner.runtime != "torch":
            raise ConfigError("+lit on a Siamese aligner needs its dense variant on the torch runtime")
        if not 0 <= level < 255 or sigma <= 0 or not 0 < min_share <= 1:
            raise ConfigError(
                f"+lit: level must be in [0, 255), sigma > 0, min_share in (0, 1]; not {level}, {sigma}, {min_share}"
            )
        self.inner = inner
        self.level, self.sigma, self.min_share = float(level), float(sigma), float(min_share)
        self.color = inner.color
        self.name = f"{inner.name}+lit"

    def config(self) -> dict[str, Any]:
        return {
            "class": "LitSNNAligner",
            "inner": self.inner.config(),
            "level": self.level,
            "sigma": self.sigma,
            "min_share": self.min_share,
            "exposure": "area-reduced",
        }

    def prepare(self, img: np.ndarray) -> MaskedDense:
        import cv2
        import numpy as np
        import torch

        dense = self.inner.prepare(img)
        if dense.feats is None:  # too narrow for a window: compare says so
            return MaskedDense(dense, None)
        h, w = dense.feats.shape[-2:]
        exposure = cv2.resize(local_exposure(to_gray(img), self.sigma), (w, h), interpolation=cv2.INTER_AREA)
        return MaskedDense(dense, torch.from_numpy((exposure >= self.level).astype(np.float32)))

    def compare(self, map_prep: MaskedDense, live_prep: MaskedDense) -> Estimate:
        import torch

        from tralign.methods.snn import windowed_curve

        if map_prep.shape != live_prep.shape:
            return Estimate.none(f"image sizes differ: {map_prep.shape} vs {live_prep.shape}")
        if map_prep.dense.flat or live_prep.dense.flat:
            from tralign.methods.base import FEATURELESS

            return Estimate.none(FEATURELESS)

        def correlate(first: MaskedDense, second: MaskedDense) -> Any:
            f, s = first.dense, second.dense
            return masked_dense_logits(
                self.inner.model,
                f.feats,
                s.feats,
                first.mask,
                second.mask,
                f.input_width,
                self.min_share,
                self.inner.window_cols(f.input_width),
            )

        try:
            with torch.inference_mode():
                shifts, sim = windowed_curve(self.inner.template, correlate, map_prep, live_prep)
        except ConfigError as err:
            return Estimate.none(str(err))
        return self.inner._estimate(shifts / map_prep.dense.scale, sim)


def lit_modifier(
    aligner: Aligner,
    level: float = 16.0,
    sigma: float = 16.0,
    oversample: int | None = None,
    min_share: float | None = None,
) -> Aligner:
    """The N strongest keypoints where the local exposure is >= level (16) grey levels (Siamese: a masked correlation)."""
    from tralign.methods.snn import SNNAligner

    # Each kind takes one of the two: grief-star-brief+lit:min_share=5 was accepted and did nothing (nor did
    # snn-xfeat+lit:oversample=8), so a user believed a setting that never reached the aligner.
    if isinstance(aligner, SNNAligner):
        if oversample is not None:
            raise ConfigError("+lit: oversample is for feature aligners; a Siamese aligner takes min_share")
        return LitSNNAligner(aligner, level=level, sigma=sigma, min_share=0.1 if min_share is None else min_share)
    if min_share is not None:
        raise ConfigError(f"+lit: min_share is for Siamese aligners (snn-xfeat...); {aligner.name!r} takes oversample")
    return LitAligner(aligner, level=level, sigma=sigma, oversample=4 if oversample is None else oversample)


MODIFIERS.register("lit", lit_modifier)
