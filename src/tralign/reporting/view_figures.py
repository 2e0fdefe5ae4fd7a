"""Figures of single pairs, drawn when a report re-runs a method on them (:mod:`tralign.reporting.views`)
or ``tralign show`` does: the match view (map above live, inliers and outliers, the vote histogram
with the estimate and the ground truth) and a similarity curve with the thesis's transforms.

Shifts are ``x_live - x_map`` in px. The figures are made and saved as in :mod:`tralign.reporting.figures`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from tralign.reporting.figures import _label, blank_figure, new_figure
from tralign.types import Estimate

#: match lines of the inliers and the outliers
INLIER_COLOR, OUTLIER_COLOR = "#1a9850", "#d73027"


def match_view_figure(
    map_img: np.ndarray,
    live_img: np.ndarray,
    map_xy: np.ndarray,
    live_xy: np.ndarray,
    estimate: Estimate,
    gt: float | None = None,
    title: str = "",
    max_lines: int = 400,
) -> Figure:
    """Map image above the live image with the matches drawn between them (inliers green,
    outliers red), and the histogram of votes ``dx = x_live - x_map`` below (thesis Figure 1).

    ``estimate.info["match_idx"]`` holds the matches after the dy gate and
    ``estimate.info["inliers"]`` their inlier mask (as ``FeatureAligner`` sets them).
    """
    i_map, i_live = estimate.info.get("match_idx", (np.zeros(0, int), np.zeros(0, int)))
    inliers = np.asarray(estimate.info.get("inliers", np.zeros(len(i_map), bool)), bool)
    h1, w1 = map_img.shape[:2]
    h2, w2 = live_img.shape[:2]
    canvas_w = max(w1, w2)
    gap = 10

    def rgb(img: np.ndarray) -> np.ndarray:
        if img.ndim == 2:
            return np.repeat(img[:, :, None], 3, axis=2)
        return img[:, :, ::-1]  # images are loaded BGR (OpenCV)

    canvas = np.full((h1 + gap + h2, canvas_w, 3), 255, np.uint8)
    canvas[:h1, :w1] = rgb(map_img)
    canvas[h1 + gap :, :w2] = rgb(live_img)
    fig = blank_figure((8, 8 * (h1 + h2 + gap) / canvas_w * 0.75 + 2.4))
    grid = fig.add_gridspec(2, 1, height_ratios=[(h1 + h2 + gap) / canvas_w * 3, 1])
    ax = fig.add_subplot(grid[0])
    ax.imshow(canvas, interpolation="nearest")
    out_idx, in_idx = np.flatnonzero(~inliers), np.flatnonzero(inliers)
    if len(out_idx) + len(in_idx) > max_lines:  # keep every inlier; thin the outliers evenly
        room = max(0, max_lines - len(in_idx))
        out_idx = out_idx[np.linspace(0, len(out_idx) - 1, room).astype(int)] if room and len(out_idx) else out_idx[:0]

    def segments(idx: np.ndarray) -> list[np.ndarray]:
        """One (2, 2) line per match: the list LineCollection documents (it iterates an array the same way)."""
        a = np.asarray(map_xy, float)[i_map[idx]]
        b = np.asarray(live_xy, float)[i_live[idx]] + [0.0, h1 + gap]
        return list(np.stack([a, b], axis=1)) if len(idx) else []

    # one collection per class (drawing hundreds of Line2D is slow); inliers on top
    ax.add_collection(LineCollection(segments(out_idx), colors=OUTLIER_COLOR, linewidths=0.4, alpha=0.5, label="outliers"))
    ax.add_collection(LineCollection(segments(in_idx), colors=INLIER_COLOR, linewidths=0.7, alpha=0.9, label="inliers"))
    ax.set_axis_off()
    shift = "no estimate" if estimate.shift is None else f"estimate {estimate.shift:+.1f} px"
    truth = "" if gt is None else f", gt {gt:+.1f} px"
    ax.set_title(
        _label(title) + f"\nmap (top) / live (bottom): {int(inliers.sum())} inliers of {len(i_map)} matches; {shift}{truth}",
        fontsize=9,
    )
    hx = fig.add_subplot(grid[1])
    if estimate.histogram is not None:
        edges, counts = (np.asarray(a, float) for a in estimate.histogram)
        hx.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="0.55")
        if estimate.shift is not None:
            hx.axvline(estimate.shift, color=INLIER_COLOR, lw=1.2, label="estimate")
        if gt is not None:
            hx.axvline(gt, color="#2166ac", lw=1.2, ls="--", label="ground truth")
        hx.legend(fontsize=8)
        used = edges[:-1][counts > 0]
        if len(used):
            pad = 3 * float(np.median(np.diff(edges)))
            lo, hi = min(used.min(), gt if gt is not None else used.min()), max(used.max(), gt if gt is not None else used.max())
            hx.set_xlim(lo - pad, hi + pad)
    else:
        hx.text(0.5, 0.5, "this method has no vote histogram", ha="center", va="center", transform=hx.transAxes)
    hx.set_xlabel("dx = x_live − x_map (px)")
    hx.set_ylabel("votes")
    return fig


def similarity_curve_figure(
    shifts: np.ndarray,
    similarity: np.ndarray,
    transformed: Mapping[str, np.ndarray | tuple[np.ndarray, np.ndarray]] | None = None,
    gt: float | None = None,
    estimate: float | None = None,
    title: str = "",
    note: str = "",
) -> Figure:
    """The similarity of each candidate shift ``x_live - x_map`` (thesis Figure 9), with the
    transformed curves (spline, Gaussian, top-hat...) where given, as values on ``shifts``
    or ``(shifts, values)`` tuples; each is scaled to [0, 1] so their peaks (triangles)
    can be compared."""

    def unit(y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, float)
        span = np.nanmax(y) - np.nanmin(y)
        return (y - np.nanmin(y)) / span if span > 0 else np.zeros_like(y)

    fig, ax = new_figure(figsize=(6.4, 3.8))
    shifts = np.asarray(shifts, float)
    ax.plot(shifts, unit(similarity), color="black", lw=1.4, label="similarity (raw)")
    for name, item in (transformed or {}).items():
        if isinstance(item, tuple):  # (shifts, values): a transform may resample (the spline's 1-px grid)
            xs, curve = np.asarray(item[0], float), np.asarray(item[1], float)
        else:
            curve = np.asarray(item, float)
            xs = shifts if len(curve) == len(shifts) else np.linspace(shifts[0], shifts[-1], len(curve))
        ax.plot(xs, unit(curve), lw=1.0, label=_label(name))
        ax.plot(xs[int(np.nanargmax(curve))], 1.0, "v", ms=5, color=ax.lines[-1].get_color())
    if estimate is not None:
        ax.axvline(estimate, color="0.2", ls=":", lw=1.2, label=f"estimate {estimate:+.1f}")
    if gt is not None:
        ax.axvline(gt, color="#2166ac", ls="--", lw=1.0, label=f"ground truth {gt:+.1f}")
    ax.set_xlabel("shift x_live − x_map (px)")
    ax.set_ylabel("similarity (scaled to [0, 1])")
    ax.set_title(_label(title) + (f"\n{_label(note)}" if note else ""), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    return fig
