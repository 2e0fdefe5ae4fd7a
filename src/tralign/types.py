"""The small typed core shared by every concern: image references, pairs and estimates.

Sign convention (used everywhere in tralign): a shift is ``x_live - x_map`` in pixels of
the images as given. A scene point at column ``x`` in the map image appears at column
``x + shift`` in the live image, so a positive shift means the scene moved right in the
live image. Ground truth follows the same convention (``gt = d_live - d_map`` for the GRIEF
layouts, see ``tralign.datasets``).
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # annotations only: the CLI's listing and help import these types, not numpy
    import numpy as np


@dataclass(frozen=True, slots=True)  # slots: a 100,000-pair data set is held in memory
class ImageRef:
    """Where an image comes from, plus what is done to it on load.

    ``crop`` is ``(x, y, width, height)`` in source pixels, applied before ``transforms``.
    ``transforms`` is a tuple of ``(name, params)`` entries looked up in
    ``tralign.images.conditions.TRANSFORMS``; ``seed`` makes random transforms deterministic.
    ``bits`` is the number of significant bits of a 16-bit file (12: a 12-bit camera's 0..4095; 16,
    the default, keeps the top byte; :func:`tralign.images.io.load_image`).
    ``load`` is :func:`tralign.images.io.load_view` of these fields.
    The ``key`` identifies the loaded pixels, so caches can share work between pairs.
    """

    path: Path
    crop: tuple[int, int, int, int] | None = None
    transforms: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    seed: int = 0
    bits: int = 16

    @property
    def key(self) -> str:
        if self.crop is None and not self.transforms and self.bits == 16:
            return str(self.path)
        fields = [self.crop, self.transforms, self.seed]
        if self.bits != 16:  # the keys of every other view stay as they were
            fields.append(self.bits)
        extra = json.dumps(fields, default=str)
        return f"{self.path}#{hashlib.sha1(extra.encode()).hexdigest()[:12]}"

    def load(self, color: bool = False) -> np.ndarray:
        from tralign.images import load_view  # on use: types.py stays dependency-light

        return load_view(self.path, color, crop=self.crop, transforms=self.transforms, seed=self.seed, bits=self.bits)


@dataclass(frozen=True, slots=True)  # slots: a 100,000-pair data set is held in memory
class Pair:
    """One map/live image pair to align.

    ``gt_shift`` is the ground-truth ``x_live - x_map`` in pixels, or ``None`` when unknown.
    ``condition`` is a label such as ``day``, ``night``, ``season_01`` or ``night(synthetic)``;
    ``sequence`` identifies the traversal/session of the live image and ``position`` the place.
    ``tags`` carry flags such as ``uncertain`` (annotator not confident).
    """

    id: str
    map_image: ImageRef
    live_image: ImageRef
    gt_shift: float | None = None
    condition: str = "all"
    sequence: str = ""
    position: int | None = None
    tags: tuple[str, ...] = ()

    def load(self, color: bool = False) -> tuple[np.ndarray, np.ndarray]:
        return self.map_image.load(color), self.live_image.load(color)


@dataclass
class Estimate:
    """The result of aligning a live image against a map image.

    ``shift`` is ``x_live - x_map`` in pixels (float), or ``None`` when the method found no
    answer ("no estimate"); such a pair counts as a failure in every statistic.
    ``score`` is the method's own raw strength of the answer (matches in the winning bin,
    correlation peak, similarity...), on a scale that differs between methods.
    ``confidence`` is the same idea mapped to ``[0, 1]`` so that methods can be compared and
    thresholded; each method documents what it means (vote share, peak ratio...). ``None``
    means the method does not report one. ``histogram`` optionally holds ``(bin_edges, counts)`` of the vote
    and ``curve`` a ``(shifts, similarity)`` pair for neural methods, for plotting.
    """

    shift: float | None
    score: float = 0.0
    confidence: float | None = None
    n_matches: int = 0
    n_inliers: int = 0
    reason: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    histogram: tuple[np.ndarray, np.ndarray] | None = None
    curve: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def found(self) -> bool:
        return self.shift is not None

    def __repr__(self) -> str:
        # The generated repr printed every array (a star-brief estimate: 13,000 characters of match
        # indices, inlier flags and vote offsets; ncc's curve as many): print(est) buried the shift.
        # Arrays show as their shape here; the fields themselves hold the full values.
        fields = [f"shift={self.shift!r}", f"confidence={self.confidence!r}", f"score={self.score!r}"]
        fields += [f"n_matches={self.n_matches}", f"n_inliers={self.n_inliers}", f"reason={self.reason!r}"]
        fields.append("info={" + ", ".join(f"{k!r}: {_short(v)}" for k, v in self.info.items()) + "}")
        fields += [f"histogram={_short(self.histogram)}", f"curve={_short(self.curve)}"]
        return f"Estimate({', '.join(fields)})"

    @classmethod
    def none(cls, reason: str, **kwargs: Any) -> Estimate:
        return cls(shift=None, reason=reason, **kwargs)

    @classmethod
    def evidence_only(cls, reason: str, confidence: float, **kwargs: Any) -> Estimate:
        """No estimate, whose curve (or votes) a fusion still sums as evidence with ``confidence``: the method
        has no answer of its own (its maximum lies at the end of its range), but its evidence on the rest of the
        shift axis is what it was."""
        est = cls.none(reason, **kwargs)
        est.info.update(evidence_only=True, evidence_confidence=float(confidence))
        return est

    @property
    def has_evidence(self) -> bool:
        """Whether a fusion may use this estimate's evidence: it has an answer, or is :meth:`evidence_only`."""
        return self.found or bool(self.info.get("evidence_only"))

    @property
    def evidence_confidence(self) -> float | None:
        """The confidence a fusion weighs the evidence by (an :meth:`evidence_only` estimate keeps its own)."""
        return self.confidence if self.found else self.info.get("evidence_confidence")


def finite_estimate(estimate: Estimate) -> Estimate:
    """``estimate``, or "no estimate" when its shift is NaN or infinite (or not a number at all): a
    method's numeric accident must count as its failure, not as an answer that breaks every
    statistic, nor as one a robot steers by (a NaN shift made a NaN turn command)."""
    shift = estimate.shift
    if shift is None or (isinstance(shift, numbers.Real) and math.isfinite(shift)):
        return estimate
    return replace(estimate, shift=None, reason=f"method returned a non-finite shift ({shift!r})")


def _short(value: Any, limit: int = 80) -> str:
    """``value`` for a repr: an array as its shape and type, anything else cut at ``limit`` characters."""
    if hasattr(value, "shape") and hasattr(value, "dtype"):
        return f"<array {tuple(value.shape)} {value.dtype}>"
    if isinstance(value, tuple) and any(hasattr(v, "shape") for v in value):
        return "(" + ", ".join(_short(v, limit) for v in value) + ")"
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
