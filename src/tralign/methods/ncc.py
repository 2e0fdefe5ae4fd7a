"""Normalised cross-correlation of the map's centre strip against the live image."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.images import to_gray
from tralign.methods import METHODS
from tralign.methods.base import FEATURELESS, Aligner, featureless
from tralign.methods.preset import Preset
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np


class CentreStripNCC(Aligner):
    """Slide the map image's centre strip over the live image (``cv2.TM_CCOEFF_NORMED``).

    The strip is ``strip_width`` of the map's width wide and leaves ``v_margin`` of its
    height at top and bottom, so vertical misalignment up to that margin is searched too.
    The best column gives ``shift = x_live - x_map`` (refined to sub-pixel by a parabola);
    shifts beyond ``(1 - strip_width) / 2`` of the width cannot be found: such a pair's best column
    is an end of the range, and the answer is that end, marked ``info["at_range_end"]`` (unlike
    the Siamese curve, whose range covers every annotated shift, ``ncc``'s +-256 px on 1024-px
    images is narrower than Stromovka's shifts of up to 297 px, so the end is often within the
    failure threshold of the truth: 52 of its 140 end answers over the robustness grid). No estimate when
    the peak correlation is below ``min_score``. ``confidence`` is the peak's distinctness on
    the column-score curve: ``1 - F / P``, ``P`` the peak and ``F`` the best score farther than
    35 px from the estimate, both above the curve's median.
    """

    def __init__(self, strip_width: float = 0.5, v_margin: float = 0.1, min_score: float = -1.0):
        if not 0 < strip_width < 1 or not 0 <= v_margin < 0.5:
            raise ConfigError("strip_width must be in (0, 1) and v_margin in [0, 0.5)")
        self.name = "ncc"
        self.strip_width = strip_width
        self.v_margin = v_margin
        self.min_score = min_score

    def config(self) -> dict[str, Any]:
        return {
            "class": "CentreStripNCC",
            "strip_width": self.strip_width,
            "v_margin": self.v_margin,
            "min_score": self.min_score,
        }

    def prepare(self, img: np.ndarray) -> np.ndarray:
        import numpy as np

        return to_gray(img).astype(np.float32)

    def compare(self, map_img: np.ndarray, live_img: np.ndarray) -> Estimate:
        import numpy as np

        h, w = map_img.shape
        sw, margin = int(round(w * self.strip_width)), int(round(h * self.v_margin))
        x0 = (w - sw) // 2
        strip = map_img[margin : h - margin, x0 : x0 + sw]
        if live_img.shape[0] < strip.shape[0] or live_img.shape[1] < strip.shape[1]:
            return Estimate.none("live image smaller than the map strip")
        if featureless(strip) or featureless(live_img):  # TM_CCOEFF_NORMED is then 1 everywhere: shift -x0, score 1
            return Estimate.none(FEATURELESS)
        import cv2  # on use: the registry imports this module to list the methods

        result = cv2.matchTemplate(live_img, strip, cv2.TM_CCOEFF_NORMED)
        column_score = result.max(axis=0)
        best = int(np.argmax(column_score))
        peak = float(column_score[best])
        if not np.isfinite(peak) or peak < self.min_score:
            return Estimate.none(f"peak correlation {peak:.3f} < {self.min_score}", score=peak)
        offset = 0.0
        if 0 < best < len(column_score) - 1:
            left, centre, right = column_score[best - 1 : best + 2]
            denom = left - 2 * centre + right
            if denom < 0:
                offset = float(0.5 * (left - right) / denom)
        from tralign.methods.peaks import peak_distinctness

        shifts = np.arange(len(column_score), dtype=float) - x0
        shift = float(best + offset - x0)
        confidence = peak_distinctness(shifts, column_score, shift)
        info = {"at_range_end": best in (0, len(column_score) - 1)}
        return Estimate(shift=shift, score=peak, confidence=confidence, curve=(shifts, column_score), info=info)


METHODS.register("ncc", Preset.of("ncc", CentreStripNCC, family="correlation"))
