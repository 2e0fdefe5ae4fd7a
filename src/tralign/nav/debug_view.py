"""What the repeat node shows about each frame, so that one can see why the robot turned.

* :func:`vote_curve`: the evidence over candidate shifts: the vote histogram of the feature
  methods (bin centres, votes) or the similarity curve of the neural ones (shifts, similarity);
* :func:`debug_image`: the map image above the live image, the kept (inlier) matches in green,
  other matches in dim red, and a caption with the shift, confidence and place.

Shifts are ``x_live - x_map`` px throughout: an inlier match joins a map point at ``x`` to a live
point at about ``x + shift``.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from tralign.types import Estimate


def vote_curve(estimate: Estimate) -> tuple[np.ndarray, np.ndarray] | None:
    """``(shifts px, values)``: histogram bin centres and votes, or the similarity curve; None if neither."""
    if estimate.histogram is not None:
        edges, counts = (np.asarray(a, float) for a in estimate.histogram)
        if len(edges) == len(counts) + 1:
            return (edges[:-1] + edges[1:]) / 2, counts
    if estimate.curve is not None:
        shifts, values = (np.asarray(a, float).ravel() for a in estimate.curve)
        if len(shifts) == len(values):
            return shifts, values
    return None


def match_points(estimate: Estimate, map_features: Any, live_features: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(map_xy, live_xy, kept)`` of the estimate's matches, when the method reports them
    (``info["match_idx"]`` into features with an ``xy`` array; ``info["inliers"]`` marks the kept ones)."""
    idx = estimate.info.get("match_idx")
    map_xy, live_xy = getattr(map_features, "xy", None), getattr(live_features, "xy", None)
    if idx is None or map_xy is None or live_xy is None:
        return None
    i_map, i_live = (np.asarray(i, int) for i in idx)
    inliers = estimate.info.get("inliers")
    kept = np.asarray(inliers, bool) if inliers is not None and len(inliers) == len(i_map) else np.zeros(len(i_map), bool)
    return np.asarray(map_xy)[i_map], np.asarray(live_xy)[i_live], kept


def _bgr(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()


def debug_image(
    map_img: np.ndarray,
    live_img: np.ndarray,
    estimate: Estimate,
    matches: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    caption: str = "",
    max_lines: int = 300,
) -> np.ndarray:
    """A BGR picture: map image on top, live image below, matches drawn between them."""
    top, bottom = _bgr(map_img), _bgr(live_img)
    if top.shape[1] != bottom.shape[1]:
        bottom = cv2.resize(bottom, (top.shape[1], round(bottom.shape[0] * top.shape[1] / bottom.shape[1])))
    canvas = np.vstack([top, bottom])
    cv2.line(canvas, (0, top.shape[0]), (canvas.shape[1] - 1, top.shape[0]), (255, 255, 255), 1)  # map above, live below
    if matches is not None:
        map_xy, live_xy, kept = matches
        order = np.argsort(kept, kind="stable")  # kept matches drawn last, on top
        for k in order[-max_lines:]:
            (x0, y0), (x1, y1) = map_xy[k], live_xy[k]
            colour = (0, 220, 0) if kept[k] else (60, 60, 160)
            cv2.line(canvas, (int(x0), int(y0)), (int(x1), int(y1) + top.shape[0]), colour, 1, cv2.LINE_AA)
    if estimate.found:
        text = f"shift {estimate.shift:+.1f} px"
        if estimate.confidence is not None:
            text += f"  conf {estimate.confidence:.2f}"
        text += f"  inliers {estimate.n_inliers}/{estimate.n_matches}"
    else:
        text = f"no estimate: {estimate.reason}"
    for row, line in enumerate(filter(None, [text, caption])):
        y = 18 + 18 * row
        cv2.putText(canvas, line, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(canvas, line, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas
