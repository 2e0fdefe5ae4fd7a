"""Feature selection by heat maps (thesis §3.2, Algorithm 1 step 13): the modifiers ``sky``
and ``selsearch`` that combine any feature aligner with a map, e.g. ``sift+sky``,
``orb+selsearch:threshold=0.4,blur=5``, ``star-brief+selsearch:mode=weight``.

``prepare`` computes the map of the image and keeps, with the features, the map's value
at every keypoint. ``compare`` matches and gates exactly as the wrapped aligner does, then

* ``mode=filter`` (default, the thesis's way): discards the matches whose map value is
  below ``threshold`` (sky: value 0 = sky, so sky features are dropped);
* ``mode=weight``: keeps every match and lets it vote with weight = its map value (the
  product of both images' values with ``source=both``).

``source`` says whose map is read: ``map`` (the map image's), ``live`` or ``both``
(default: a match must pass in both images). ``stage=features`` (filter mode only) drops
the keypoints before matching instead of the matches after it, so masked features cannot
take part in the cross-check either. ``color=true`` loads the images in colour for the map
(the wrapped aligner still gets ``cv2.cvtColor`` gray, which can differ by rounding from
directly decoded gray, so compare against a plain run only with ``color=false``, default).

Map parameters: ``sky``: ``refine``, ``work_width`` (see :class:`~tralign.heatmaps.SkyConfig`);
``selsearch``: ``blur`` (Gaussian sigma in px, 0 = none), ``ss_mode`` (fast, quality,
single), ``width`` (Selective Search's working width), ``cache`` (use the on-disk box
cache, default true). Shifts are ``x_live - x_map`` in pixels, as everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np

    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.features.keypoints import Features

MapFn = Callable[["np.ndarray"], "np.ndarray"]


@dataclass
class MappedFeatures:
    """Features of one image plus the map's value at each keypoint (and the map's coverage)."""

    features: Features
    values: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.features)


def sample_map(heat: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map values at keypoint positions ``(x, y)`` (nearest pixel, clipped to the image)."""
    import numpy as np

    if len(xy) == 0:
        return np.zeros(0, np.float64)
    h, w = heat.shape[:2]
    cols = np.clip(np.rint(xy[:, 0]).astype(int), 0, w - 1)
    rows = np.clip(np.rint(xy[:, 1]).astype(int), 0, h - 1)
    return heat[rows, cols].astype(np.float64)


class MaskedAligner(Aligner):
    """A feature aligner whose matches are selected or weighted by a per-image map."""

    def __init__(
        self,
        inner: Aligner,
        kind: str,
        map_fn: MapFn,
        map_config: dict[str, Any],
        mode: str = "filter",
        threshold: float = 0.5,
        source: str = "both",
        stage: str = "matches",
        color: bool = False,
    ):
        from tralign.methods.features.aligner import FeatureAligner  # the engines load with a method, not with the registry

        if not isinstance(inner, FeatureAligner):
            raise ConfigError(f"+{kind} needs a feature aligner (sift, orb, ...), not {inner.name!r}")
        if not inner.matches_live_keypoints:
            # its live "matches" are cells of a dense map: the live image's keypoint values would be read at cell indices
            raise ConfigError(
                f"+{kind} weighs each match by its keypoints in both images; {inner.name} matches the map image's keypoints "
                "into the live image's dense map, which has no keypoints to weigh"
            )
        if mode not in ("filter", "weight"):
            raise ConfigError(f"+{kind}: mode must be 'filter' or 'weight', not {mode!r}")
        if source not in ("map", "live", "both"):
            raise ConfigError(f"+{kind}: source must be 'map', 'live' or 'both', not {source!r}")
        if stage not in ("matches", "features"):
            raise ConfigError(f"+{kind}: stage must be 'matches' or 'features', not {stage!r}")
        if stage == "features" and mode == "weight":
            raise ConfigError(f"+{kind}: stage=features only works with mode=filter")
        self.inner: FeatureAligner = inner
        self.kind = kind
        self.map_fn = map_fn
        self.map_config = map_config
        self.mode, self.threshold, self.source, self.stage = mode, float(threshold), source, stage
        self.color = bool(color) or inner.color
        self.name = f"{inner.name}+{kind}"

    def config(self) -> dict[str, Any]:
        return {
            "class": "MaskedAligner",
            "inner": self.inner.config(),
            "map": self.kind,
            "map_config": self.map_config,
            "mode": self.mode,
            "threshold": self.threshold,
            "source": self.source,
            "stage": self.stage,
            "color": self.color,
        }

    def heat_map(self, img: np.ndarray) -> np.ndarray:
        return self.map_fn(img)

    def prepare(self, img: np.ndarray) -> MappedFeatures:
        heat = self.heat_map(img)
        inner_img = img if self.inner.color or not self.color else to_gray(img)
        feats = self.inner.prepare(inner_img)
        values = sample_map(heat, feats.xy)
        info = {"map_mean": float(heat.mean()), "n_features": len(feats)}
        # With source=both the keypoints can be dropped here; a one-sided source is applied
        # in compare, where it is known which side of the pair an image is on.
        if self.stage == "features" and self.source == "both":
            keep = values >= self.threshold
            info["n_masked_features"] = int((~keep).sum())
            feats, values = feats.subset(keep), values[keep]
        return MappedFeatures(feats, values, info)

    def compare(self, map_prep: MappedFeatures, live_prep: MappedFeatures) -> Estimate:
        import numpy as np

        from tralign.methods.features.keypoints import reference_scale

        mf, lf = map_prep.features, live_prep.features
        mv, lv = map_prep.values, live_prep.values
        if self.stage == "features" and self.source != "both":
            # One-sided feature masking: only the named side loses its masked keypoints.
            if self.source == "map":
                keep = mv >= self.threshold
                mf, mv = mf.subset(keep), mv[keep]
            else:
                keep = lv >= self.threshold
                lf, lv = lf.subset(keep), lv[keep]
        info: dict[str, Any] = {"backend": mf.backend, "n_map": len(mf), "n_live": len(lf), "map": self.kind}
        dx, i_map, i_live = self.inner.gated_matches(mf, lf)
        w_map, w_live = mv[i_map], lv[i_live]
        weights: np.ndarray | None = None
        kept = np.ones(len(dx), bool)
        if self.stage == "matches":
            if self.mode == "filter":
                if self.source in ("map", "both"):
                    kept &= w_map >= self.threshold
                if self.source in ("live", "both"):
                    kept &= w_live >= self.threshold
            else:
                weights = {"map": w_map, "live": w_live, "both": w_map * w_live}[self.source]
        info["match_idx_all"] = (i_map, i_live)
        info["kept"] = kept
        info["n_dropped"] = int((~kept).sum())
        dx, i_map, i_live = dx[kept], i_map[kept], i_live[kept]
        if weights is not None:
            weights = weights[kept]
        info["match_idx"] = (i_map, i_live)
        return self.inner.vote(dx, info, weights=weights, after=f"gating and {self.kind} map", scale=reference_scale(mf))


def _common(params: dict[str, Any], threshold: float) -> dict[str, Any]:
    keys = ("mode", "threshold", "source", "stage", "color")
    return {"threshold": threshold, **{k: params.pop(k) for k in keys if k in params}}


def _reject_unknown(kind: str, params: dict[str, Any]) -> None:
    if params:
        raise ConfigError(f"+{kind}: unknown parameter(s) {', '.join(sorted(params))}")


def sky_modifier(aligner: Aligner, **params: Any) -> MaskedAligner:
    """Drop matches on sky (Shen & Wang sky detector; 0 = sky, 1 = rest)."""
    from tralign.heatmaps.sky import SkyConfig, sky_mask

    common = _common(params, threshold=0.5)
    sky_keys = {"refine", "work_width", "t_min", "t_max", "n_thresholds", "gamma"}
    sky_cfg = SkyConfig(**{k: params.pop(k) for k in list(params) if k in sky_keys})
    _reject_unknown("sky", params)
    return MaskedAligner(aligner, "sky", lambda img: sky_mask(img, sky_cfg), sky_cfg.as_dict(), **common)


def selsearch_modifier(aligner: Aligner, **params: Any) -> MaskedAligner:
    """Drop matches where the Selective Search box density is low (below 0.25 of its range)."""
    from tralign.heatmaps.selective_search import SelectiveSearchConfig, selective_search_map

    common = _common(params, threshold=0.25)
    blur = float(params.pop("blur", 10.0))
    if blur < 0:  # refused here, with the spec, rather than at the first image
        raise ConfigError(f"+selsearch: blur must be >= 0 px (0: none), not {blur:g}")
    use_cache = bool(params.pop("cache", True))
    ss_params: dict[str, Any] = {}
    if "ss_mode" in params:
        ss_params["mode"] = params.pop("ss_mode")
    for key in ("width", "k", "sigma", "max_boxes"):
        if key in params:
            ss_params[key] = params.pop(key)
    if "strategies" in params:
        ss_params["strategies"] = tuple(str(params.pop("strategies")).split("/"))
    _reject_unknown("selsearch", params)
    ss_cfg = SelectiveSearchConfig(**ss_params)

    def make_map(img: np.ndarray) -> np.ndarray:
        return selective_search_map(img, ss_cfg, blur_sigma=blur, cache=use_cache)

    return MaskedAligner(aligner, "selsearch", make_map, {**ss_cfg.as_dict(), "blur": blur}, **common)


# what make_method converts these modifiers' spec values to (they take **params, so their signatures cannot say)
_COMMON_TYPES = {"mode": str, "threshold": float, "source": str, "stage": str, "color": bool}
setattr(  # noqa: B010 - a function attribute, which mypy would refuse as an assignment
    sky_modifier,
    "param_types",
    {
        **_COMMON_TYPES,
        "refine": bool,
        "work_width": int | None,
        "t_min": float,
        "t_max": float,
        "n_thresholds": int,
        "gamma": float,
    },
)
setattr(  # noqa: B010
    selsearch_modifier,
    "param_types",
    {
        **_COMMON_TYPES,
        "blur": float,
        "cache": bool,
        "ss_mode": str,
        "width": int | None,
        "k": float,
        "sigma": float,
        "max_boxes": int | None,
        "strategies": str,
    },
)
MODIFIERS.register("sky", sky_modifier)
MODIFIERS.register("selsearch", selsearch_modifier)
