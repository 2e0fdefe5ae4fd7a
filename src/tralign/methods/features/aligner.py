"""The feature aligner: extract, match, gate by ``|dy|``, vote (the pipeline in ``tralign.methods.features``).

The returned shift follows tralign's convention: ``x_live - x_map`` in pixels of the images as given, also with
``reference_width`` (keypoints found on a resized copy are mapped back; the gate and the vote work in reference
pixels and the shift is converted back).
"""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

import numpy as np

from tralign.methods.base import Aligner
from tralign.methods.features.config import FeatureConfig
from tralign.methods.features.grief import comparisons_info
from tralign.methods.features.keypoints import Features, extract_features, image_height, reference_scale
from tralign.methods.features.matching import match_features
from tralign.methods.peaks import vote_confidence, vote_histogram
from tralign.types import Estimate


class FeatureAligner(Aligner):
    """Feature matching + histogram voting. See the module docstring for the pipeline."""

    #: whether ``gated_matches``' third array indexes the live image's keypoints (what +sky and +selsearch weight a
    #: match by); False where the live side is a dense map (grief-xfeat-guided: the index of a cell)
    matches_live_keypoints = True

    def __init__(self, name: str, config: FeatureConfig):
        self.name = name
        self.feature_config = config

    def config(self) -> dict[str, Any]:
        return {"class": "FeatureAligner", **self.feature_fields()}

    def feature_fields(self) -> dict[str, Any]:
        """The feature config as recorded; without ``reference_width`` / ``reference_height`` when unset, so the
        configuration (and the cache keys) of every method without them stay as they were."""
        fields = asdict(self.feature_config)
        for name in ("reference_width", "reference_height"):
            if fields[name] is None:
                del fields[name]
        return fields

    def prepare(self, img: np.ndarray) -> Features:
        return extract_features(self.feature_config, img)

    def compare(self, map_feats: Features, live_feats: Features) -> Estimate:
        info: dict[str, Any] = {"backend": map_feats.backend, "n_map": len(map_feats), "n_live": len(live_feats)}
        dx, i_map, i_live = self.gated_matches(map_feats, live_feats)
        info["match_idx"] = (i_map, i_live)
        return self.vote(dx, info, scale=reference_scale(map_feats))

    def match(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
        """``(i_map, i_live)`` of the accepted matches; learned matchers (LightGlue) override it."""
        return match_features(self.feature_config, map_feats, live_feats)

    def gated_matches(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dx, i_map, i_live)`` of the matches with ``|dy| < max_dy``; ``dx = x_live - x_map`` in pixels of the
        images as given (with ``reference_width`` ``|dy|`` is compared in reference pixels, with ``reference_height``
        to ``max_dy x height / reference_height``)."""
        cfg = self.feature_config
        i_map, i_live = self.match(map_feats, live_feats)
        d = live_feats.xy[i_live] - map_feats.xy[i_map] if len(i_map) else np.zeros((0, 2))
        scale = reference_scale(map_feats)
        dy = d[:, 1] if scale is None else d[:, 1] * scale[1]
        limit = cfg.max_dy if cfg.reference_height is None else cfg.max_dy * image_height(map_feats) / cfg.reference_height
        gate = np.abs(dy) < limit
        return d[gate, 0], i_map[gate], i_live[gate]

    def vote(
        self,
        dx: np.ndarray,
        info: dict[str, Any],
        weights: np.ndarray | None = None,
        after: str = "gating",
        scale: tuple[float, float] | None = None,
    ) -> Estimate:
        """The histogram vote on gated displacements, or "no estimate" with the reason.

        ``weights`` (one per vote) are used by heat-map modifiers; the score is then the
        summed weight of the inliers instead of their count. ``scale`` (the map's
        :func:`reference_scale`): the vote is taken on ``dx`` in reference pixels, and its shift and histogram are
        converted back to pixels of the images as given (``info["dx"]``, which fusion re-votes, stays in those).
        """
        cfg = self.feature_config
        if len(dx) < cfg.min_matches or len(dx) == 0:
            return Estimate.none(f"{len(dx)} matches after {after} (< {max(cfg.min_matches, 1)})", n_matches=len(dx), info=info)
        to_ref = 1.0 if scale is None else scale[0]
        votes = dx if scale is None else dx * to_ref
        vote = vote_histogram(votes, cfg.bin_width, cfg.vote_range, cfg.n_offsets, cfg.inlier_radius, weights=weights)
        n_in = int(vote.inliers.sum())
        info["inliers"] = vote.inliers
        # in the vote's own pixels, reference ones with a scale (its 35 px "far" radius too)
        confidence = vote_confidence(vote) if vote.shift is not None else 0.0
        if scale is not None:
            vote = replace(vote, edges=vote.edges / to_ref, shift=None if vote.shift is None else vote.shift / to_ref)
        hist = (vote.edges, vote.counts)
        if vote.shift is None or n_in < cfg.min_inliers:
            return Estimate.none(
                f"{n_in} inliers (< {max(cfg.min_inliers, 1)})", n_matches=len(dx), n_inliers=n_in, info=info, histogram=hist
            )
        score = float(n_in) if weights is None else float(weights[vote.inliers].sum())
        # kept for fusion, which re-votes every member's displacements on one shift axis
        info["dx"], info["vote_weights"] = dx, weights
        return Estimate(
            shift=vote.shift, score=score, confidence=confidence, n_matches=len(dx), n_inliers=n_in, info=info, histogram=hist
        )


class GriefAligner(FeatureAligner):
    """A feature aligner whose config also names its comparisons' hash and training set."""

    def config(self) -> dict[str, Any]:
        return {**super().config(), **comparisons_info(self.feature_config.comparisons or "")}
