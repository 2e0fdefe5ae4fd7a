"""The engine of ``grief-xfeat-guided`` (its preset and the method, fixed before any run, are in
:mod:`tralign.methods.xfeat_guided`): the map image's XFeat keypoints matched into the live image's
dense XFeat descriptor map, then the feature aligners' histogram vote. Shift = ``x_live - x_map`` in
pixels of the images as given.

A cell's position is where XFeat's own descriptor sampling reads that cell exactly: a keypoint at
network-input pixel ``u`` is sampled at cell coordinate ``u * cells / (pixels - 1) - 0.5``
(``InterpolateSparse2d``, ``align_corners=False``), so cell ``j``'s centre is at
``(j + 0.5) * (pixels - 1) / cells`` network-input pixels, mapped to the image as keypoints are.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tralign.methods.base import FEATURELESS
from tralign.methods.features.config import FeatureConfig, LearnedOptions
from tralign.methods.features.keypoints import Features
from tralign.methods.features.learned import LearnedFeatureAligner
from tralign.methods.features.networks import capture
from tralign.types import Estimate


class GuidedXFeatAligner(LearnedFeatureAligner):
    """Map keypoints against the live image's dense XFeat descriptors, then the GRIEF vote (module docstring).

    Returns ``x_live - x_map`` in pixels of the images as given. The modifiers that select keypoints (``+lit``,
    ``+deglare:mask=true``) select the map image's only: the live image's dense map is used whole. ``+sky`` and
    ``+selsearch``, which weigh a match by its keypoint in each image, refuse it.
    """

    matches_live_keypoints = False

    def __init__(self, name: str, config: FeatureConfig, options: LearnedOptions, mutual: bool = False):
        super().__init__(name, config, options)
        self.mutual = mutual

    def config(self) -> dict[str, Any]:
        out = {**super().config(), "class": "GuidedXFeatAligner", "live": "dense"}
        if self.mutual:  # the default leaves the configuration (and cache keys) as measured
            out["mutual"] = True
        return out

    def prepare(self, img: np.ndarray) -> Features:
        with capture() as box:
            feats = super().prepare(img)
        if "feats" not in box:  # the hook sits on XFeat's network: nothing else runs it
            raise RuntimeError(f"{self.name}: XFeat's forward pass did not hand over its dense descriptors")
        dense = box["feats"][0].float().numpy()  # (64, rows, cols) in the network's (32-rounded) input
        norm = np.linalg.norm(dense, axis=0, keepdims=True)
        dense = dense / np.maximum(norm, 1e-12)  # as XFeat's F.normalize(M1, dim=1)
        pass_h, pass_w = box["input_hw"]
        small_w, small_h = feats.extra["size"]
        gray_hw = img.shape[:2]
        rows, cols = dense.shape[1:]
        feats.extra["dense"] = np.ascontiguousarray(dense.reshape(dense.shape[0], -1).T)  # (rows * cols, 64)
        feats.extra["dense_hw"] = (rows, cols)
        feats.extra["cell_x"] = _cell_centres(cols, pass_w, small_w, gray_hw[1])
        feats.extra["cell_y"] = _cell_centres(rows, pass_h, small_h, gray_hw[0])
        return feats

    def gated_matches(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dx, i_map, best live cell)``: each map keypoint's best live cell among the rows within ``max_dy``;
        with ``mutual`` only the keypoints that are also their cell's best among the map keypoints it is in the
        gate of (ties to the lower index, as ``argmax``)."""
        rows, cols = live_feats.extra["dense_hw"]
        cell_x, cell_y = live_feats.extra["cell_x"], live_feats.extra["cell_y"]
        dense = live_feats.extra["dense"]
        if len(map_feats) == 0:
            return np.zeros(0), np.zeros(0, int), np.zeros(0, int)
        sim = (map_feats.descriptors @ dense.T).reshape(len(map_feats), rows, cols)
        in_band = np.abs(cell_y[None, :] - map_feats.xy[:, 1:2]) < self.feature_config.max_dy  # (keypoints, rows)
        sim = np.where(in_band[:, :, None], sim, -np.inf)
        has_band = in_band.any(axis=1)
        flat = sim.reshape(len(map_feats), -1)
        best = np.argmax(flat, axis=1)
        i_map = np.nonzero(has_band)[0]
        best = best[i_map]
        if self.mutual:
            # out-of-gate pairs are -inf, so a cell's argmax over the keypoints is taken among those in its gate
            back = np.argmax(flat, axis=0)
            keep = back[best] == i_map
            i_map, best = i_map[keep], best[keep]
        r, c = np.divmod(best, cols)
        x_live = cell_x[c] + _parabola(sim[i_map, r], c) * _pitch(cell_x)
        return x_live - map_feats.xy[i_map, 0], i_map, best

    def match(self, map_feats: Features, live_feats: Features) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError("grief-xfeat-guided matches into the live image's dense map (gated_matches)")

    def compare(self, map_feats: Features, live_feats: Features) -> Estimate:
        info: dict[str, Any] = {
            "backend": "xfeat-guided",
            "n_map": len(map_feats),
            "n_live_cells": len(live_feats.extra["dense"]),
        }
        if map_feats.extra.get("flat") or live_feats.extra.get("flat"):
            return Estimate.none(FEATURELESS, info=info)
        dx, i_map, cells = self.gated_matches(map_feats, live_feats)
        info["guided_idx"] = (i_map, cells)  # map keypoint -> live cell (row-major), not a live keypoint
        return self.vote(dx, info)


def _cell_centres(cells: int, pass_px: int, small_px: int, image_px: int) -> np.ndarray:
    """Where XFeat's sampling reads each cell exactly, in pixels of the image as given (module docstring)."""
    in_pass = (np.arange(cells) + 0.5) * (pass_px - 1) / cells
    in_small = in_pass * small_px / pass_px  # XFeat's own rescaling of its keypoints (rw1, rh1)
    return (in_small + 0.5) * image_px / small_px - 0.5  # as to_image_pixels maps keypoints


def _pitch(centres: np.ndarray) -> float:
    return float(centres[1] - centres[0]) if len(centres) > 1 else 0.0


def _parabola(row_sims: np.ndarray, col: np.ndarray) -> np.ndarray:
    """Sub-cell offset (in cells, within +-0.5) of each match's peak from the parabola through its best cell and
    the two horizontal neighbours; 0 in the first and last column and where the three are flat."""
    n, cols = row_sims.shape
    offset = np.zeros(n)
    inner = (col > 0) & (col < cols - 1)
    idx = np.nonzero(inner)[0]
    left, centre, right = (row_sims[idx, col[idx] + k] for k in (-1, 0, 1))
    curvature = left - 2 * centre + right  # <= 0: the centre is its row's maximum
    ok = curvature < 0
    offset[idx[ok]] = 0.5 * (left[ok] - right[ok]) / curvature[ok]
    return offset
