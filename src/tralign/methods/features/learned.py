"""Shared code of the learned local-feature aligners (XFeat, ALIKED, DISK; mutual nearest
neighbour or LightGlue), followed by the SAME ``|dy|`` gate and histogram vote as the classic
aligners (:class:`~tralign.methods.features.aligner.FeatureAligner`, which this subclasses).

Pipeline: ``prepare`` runs the network once per image (optionally on a copy reduced by
``scale``) and keeps the ``n_features`` strongest keypoints, mapped back to pixels of the
image as given; ``compare`` matches two prepared images (mutual nearest neighbour on the
L2-normalised descriptors, or LightGlue), drops matches with ``|dy| >= max_dy`` and turns the
displacements ``dx = x_live - x_map`` into one shift with the chosen ``estimator``:

* ``vote``: the histogram vote of the classic aligners (fullest bin, mean of its matches);
* ``weighted``: the same vote with each match counted by the matcher's confidence (LightGlue's
  match probability; for nearest neighbours the descriptors' cosine similarity);
* ``median`` / ``trimmed``: the median / 25 %-trimmed mean of all gated ``dx`` (a learned
  matcher leaves few outliers, so a robust mean may beat a 20-px bin).

Every estimator returns the vote histogram as well (other methods fuse histograms). The
shift follows tralign's convention: ``x_live - x_map`` in pixels of the images as given.

The networks and their weights are in ``tralign.methods.features.networks``; the options and
presets in ``tralign.methods.features.config``.
"""

from __future__ import annotations

import threading
from dataclasses import asdict
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError, DataError
from tralign.images import to_gray
from tralign.images.io import uint8_hint
from tralign.methods.base import FEATURELESS, featureless
from tralign.methods.features.adapter import apply_adapter, load_adapter
from tralign.methods.features.aligner import FeatureAligner
from tralign.methods.features.config import FeatureConfig, LearnedOptions
from tralign.methods.features.keypoints import Features, to_image_pixels
from tralign.methods.features.networks import NETWORKS, _lightglue, check_available, detect
from tralign.types import Estimate


def network_input(gray: np.ndarray, scale: float) -> np.ndarray:
    """The grey image at ``scale`` (INTER_AREA, at least 32 px a side): what the network sees."""
    if scale == 1.0 and min(gray.shape[:2]) >= 32:  # also at scale 1: XFeat rounds a side down to 32s (0 px: ZeroDivision)
        return gray
    size = (max(32, round(gray.shape[1] * scale)), max(32, round(gray.shape[0] * scale)))
    return cv2.resize(gray, size, interpolation=cv2.INTER_AREA)


class LearnedFeatureAligner(FeatureAligner):
    """Learned keypoints + descriptors, matched by mutual nearest neighbour or LightGlue, then
    the classic ``|dy|`` gate and histogram vote (see the module docstring).

    Returns ``x_live - x_map`` in pixels of the images as given, also with ``scale < 1``.
    """

    def __init__(self, name: str, config: FeatureConfig, options: LearnedOptions):
        check_available(options.network, options.matcher, options.runtime)
        if options.ratio_apart > 0 and config.ratio is None:
            raise ConfigError("ratio_apart is where the ratio test seeks its second neighbour: give ratio= too")
        super().__init__(name, config)
        self.options = options
        self._adapter = None if options.adapter is None else load_adapter(options.adapter)
        self._local = threading.local()  # the matcher's confidences of the pair being compared

    def config(self) -> dict[str, Any]:
        network = NETWORKS[self.options.network]
        files = [network.weights]
        if self.options.matcher == "lightglue":
            files.append(network.lightglue)
        options = asdict(self.options)
        if options["runtime"] == "torch":  # the default leaves the configuration (and cache keys) as they were
            del options["runtime"]
        if self._adapter is None:  # likewise without an adapter
            del options["adapter"]
        else:
            options["adapter_sha256"] = self._adapter[1]
        if not options["ratio_apart"]:  # likewise with OpenCV's ratio test
            del options["ratio_apart"]
        if options["reference_width"] is None:  # likewise with scale as given
            del options["reference_width"]
        # its reference_width is the options' (the feature config's stays unset)
        return {"class": "LearnedFeatureAligner", **self.feature_fields(), **options, "weights": files}

    def prepare(self, img: np.ndarray) -> Features:
        if img.dtype != np.uint8:
            # the networks take uint8 / 255: a float image in [0, 1] reached ALIKED nearly black (no
            # keypoints, "0 matches"), and XFeat's answer on 16-bit or float frames held only by its input norm
            raise DataError(f"{self.name} takes uint8 grayscale or BGR images, not {img.dtype}{uint8_hint(img.dtype)}")
        gray = to_gray(img)
        small = network_input(gray, self.network_scale(gray.shape[1]))
        opts = self.options
        kpts, scores, desc = detect(opts.network, opts.detection_threshold, self.feature_config.n_features, small, opts.runtime)
        xy = to_image_pixels(kpts, gray.shape[:2], small.shape[:2])
        if self._adapter is not None:
            desc = apply_adapter(desc, self._adapter[0])
        feats = Features(xy, scores, desc, binary=False, backend=self.options.network)
        # LightGlue sees the keypoints in the network's own image
        feats.extra = {
            "kpts": kpts.astype(np.float32),
            "size": (small.shape[1], small.shape[0]),
            "flat": featureless(gray),
            "image_height": gray.shape[0],
        }
        return feats

    def network_scale(self, width: int) -> float:
        """The factor the network's input is resized by for an image ``width`` px wide: ``scale``, or with
        ``reference_width`` ``scale x reference_width / width`` (``scale=0.5,reference_width=1024``: a 512 px wide
        input from every camera, as from the 1024 px wide data sets)."""
        ref = self.options.reference_width
        return self.options.scale if ref is None else self.options.scale * float(ref) / width

    def match(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
        if self.options.matcher == "mnn":
            if self.options.ratio_apart > 0:
                i_map, i_live = apart_ratio_matches(
                    map_feats.descriptors,
                    live_feats.descriptors,
                    live_feats.extra["kpts"],
                    self.feature_config.ratio or 1.0,
                    self.options.ratio_apart,
                    self.feature_config.cross_check,
                )
            else:
                i_map, i_live = super().match(map_feats, live_feats)
            # descriptors are L2-normalised: the dot product is the cosine similarity
            conf = (
                np.einsum("ij,ij->i", map_feats.descriptors[i_map], live_feats.descriptors[i_live]) if len(i_map) else np.zeros(0)
            )
        else:
            i_map, i_live, conf = self._lightglue_match(map_feats, live_feats)
        by_map = np.zeros(len(map_feats))
        by_map[i_map] = np.clip(conf, 0.0, 1.0)
        self._local.confidence_by_map = by_map  # one-to-one matches: a map keypoint has one confidence
        return i_map, i_live

    def _lightglue_match(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        import torch

        if len(map_feats) == 0 or len(live_feats) == 0:
            return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
        glue = _lightglue(self.options.network)

        def side(f: Features) -> dict[str, torch.Tensor]:
            return {
                "keypoints": torch.tensor(f.extra["kpts"])[None],
                "descriptors": torch.tensor(f.descriptors)[None],
                "image_size": torch.tensor([f.extra["size"]], dtype=torch.float32),
            }

        with torch.inference_mode():
            out = glue({"image0": side(map_feats), "image1": side(live_feats)})
        # LightGlue's own filter (score > threshold, compared in the scores' float32 as it does), here:
        # setting the shared matcher's threshold per call let an aligner in another thread match with this one's
        keep = out["scores"][0] > self.options.filter_threshold
        pairs = out["matches"][0][keep].numpy().astype(int)
        return pairs[:, 0], pairs[:, 1], out["scores"][0][keep].double().numpy()

    def compare(self, map_feats: Features, live_feats: Features) -> Estimate:
        info: dict[str, Any] = {"backend": map_feats.backend, "n_map": len(map_feats), "n_live": len(live_feats)}
        if map_feats.extra.get("flat") or live_feats.extra.get("flat"):
            # DISK still ranks the maxima of a flat score map and LightGlue pairs its identical
            # descriptors in place: two black frames gave a shift of 0.0
            return Estimate.none(FEATURELESS, info=info)
        dx, i_map, i_live = self.gated_matches(map_feats, live_feats)
        info["match_idx"] = (i_map, i_live)
        confidence = self._local.confidence_by_map[i_map]
        estimator = self.options.estimator
        est = self.vote(dx, info, weights=confidence if estimator == "weighted" else None)
        if est.found and estimator in ("median", "trimmed"):
            # the histogram (and its score) stay the vote's; only the point estimate changes
            est.shift = float(np.median(dx)) if estimator == "median" else _trimmed_mean(dx, 0.25)
        return est


def apart_ratio_matches(
    a: np.ndarray, b: np.ndarray, live_points: np.ndarray, ratio: float, apart: float, cross_check: bool
) -> tuple[np.ndarray, np.ndarray]:
    """``(i_map, i_live)``: each map descriptor's nearest live descriptor (L2), kept if it is nearer than ``ratio``
    times the nearest live descriptor whose keypoint (``live_points``, network-input px) lies more than ``apart`` px
    from the best one's (none that far: kept), and with ``cross_check`` if the map descriptor is that live
    descriptor's nearest too. Ties go to the lower index, and an exact tie with the second fails the test."""
    if not len(a) or not len(b):
        return np.zeros(0, int), np.zeros(0, int)
    a64, b64 = a.astype(np.float64), b.astype(np.float64)
    d2 = np.einsum("ij,ij->i", a64, a64)[:, None] + np.einsum("ij,ij->i", b64, b64)[None] - 2 * (a64 @ b64.T)
    np.maximum(d2, 0, out=d2)
    rows = np.arange(len(a))
    best = np.argmin(d2, axis=1)
    pts = np.asarray(live_points, np.float64)
    gap = pts[:, None, :] - pts[None, :, :]
    far = np.einsum("ijk,ijk->ij", gap, gap) > apart * apart  # live keypoint j is far from live keypoint i
    second = np.where(far[best], d2, np.inf).min(axis=1)
    keep = np.sqrt(d2[rows, best]) < ratio * np.sqrt(second)
    if cross_check:
        keep &= np.argmin(d2, axis=0)[best] == rows
    return rows[keep], best[keep]


def _trimmed_mean(values: np.ndarray, cut: float) -> float:
    v = np.sort(values)
    k = int(len(v) * cut)
    return float(v[k : len(v) - k].mean()) if len(v) > 2 * k else float(np.median(v))
