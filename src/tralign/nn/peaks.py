"""Peak picking on a similarity curve with the thesis's transforms (§5.2.1, Figure 9).

A curve is ``(shifts, similarity)`` with evenly spaced shifts (``x_live - x_map`` px).
Transforms: ``none``; ``spline`` (cubic spline through the samples, evaluated on a 1-px
grid); ``gauss`` (Gaussian blur, removes sudden changes); ``tophat`` (white top-hat:
the curve minus its morphological opening, which removes a slowly varying background so a
narrow true peak beats a broad hump); ``tophat-gauss`` (top-hat, then blur).
Thesis Algorithm 2 takes ``argmax``; with ``subpixel`` a parabola through the maximum and
its two neighbours refines it.
"""

from __future__ import annotations

import numpy as np
from scipy import interpolate, ndimage

from tralign.errors import ConfigError

PEAK_TRANSFORMS = ("none", "spline", "gauss", "tophat", "tophat-gauss")


def transform_curve(
    shifts: np.ndarray, sim: np.ndarray, transform: str = "none", sigma: float = 2.0, tophat_size: int = 15
) -> tuple[np.ndarray, np.ndarray]:
    """The transformed curve; ``sigma`` and ``tophat_size`` are in curve samples."""
    shifts = np.asarray(shifts, dtype=np.float64)
    sim = np.asarray(sim, dtype=np.float64)
    if transform not in PEAK_TRANSFORMS:
        raise ConfigError(f"unknown peak transform {transform!r}; known: {', '.join(PEAK_TRANSFORMS)}")
    if transform == "none" or len(sim) < 4:
        return shifts, sim
    if transform == "spline":
        fine = np.arange(shifts[0], shifts[-1] + 1e-9, 1.0)
        return fine, interpolate.CubicSpline(shifts, sim)(fine)
    out = sim
    if transform.startswith("tophat"):
        out = ndimage.white_tophat(out, size=max(3, int(tophat_size)), mode="nearest")
    if transform.endswith("gauss"):
        out = ndimage.gaussian_filter1d(out, sigma, mode="nearest")
    return shifts, out


def peak(shifts: np.ndarray, values: np.ndarray, subpixel: bool = True) -> tuple[float, float]:
    """``(shift, value)`` at the curve's maximum, parabola-refined between samples."""
    i = int(np.argmax(values))
    best = float(shifts[i])
    if subpixel and 0 < i < len(values) - 1:
        left, mid, right = values[i - 1], values[i], values[i + 1]
        denom = left - 2 * mid + right
        if denom < 0:
            offset = 0.5 * (left - right) / denom  # in samples, within (-0.5, 0.5)
            best += float(offset) * float(shifts[i + 1] - shifts[i])
    return best, float(values[i])


def find_peak(
    shifts: np.ndarray, sim: np.ndarray, transform: str = "none", subpixel: bool = True, sigma: float = 2.0, tophat_size: int = 15
) -> tuple[float, float]:
    xs, ys = transform_curve(shifts, sim, transform, sigma=sigma, tophat_size=tophat_size)
    # the spline is already on a 1-px grid: a parabola would only add noise
    return peak(xs, ys, subpixel=subpixel and transform != "spline")
