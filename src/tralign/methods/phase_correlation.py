"""Phase correlation of the whole images (OpenCV ``phaseCorrelate``), a non-feature baseline."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from tralign.images import to_gray
from tralign.methods import METHODS
from tralign.methods.base import FEATURELESS, Aligner, featureless
from tralign.methods.preset import Preset
from tralign.types import Estimate

if TYPE_CHECKING:
    import numpy as np


class PhaseCorrelation(Aligner):
    """Translation from the normalised cross-power spectrum of the two images.

    Shifts wrap around the image width, so only ``|shift| < width / 2`` is recoverable.
    ``min_response`` (the normalised peak height, 0..1) below which there is no estimate.
    ``confidence`` is that peak height (OpenCV's response, already in [0, 1]).
    """

    def __init__(self, window: bool = True, min_response: float = 0.0):
        self.name = "phase-correlation"
        self.window = window
        self.min_response = min_response

    def config(self) -> dict[str, Any]:
        return {"class": "PhaseCorrelation", "window": self.window, "min_response": self.min_response}

    def prepare(self, img: np.ndarray) -> np.ndarray:
        import numpy as np

        return to_gray(img).astype(np.float32)

    def compare(self, map_img: np.ndarray, live_img: np.ndarray) -> Estimate:
        import cv2  # on use: the registry imports this module to list the methods
        import numpy as np

        if map_img.shape != live_img.shape:
            return Estimate.none(f"image sizes differ: {map_img.shape} vs {live_img.shape}")
        if featureless(map_img) or featureless(live_img):  # black: half the width at response 0; grey: 0 at 0.94
            return Estimate.none(FEATURELESS)
        if self.window:
            # Windowed here, not by phaseCorrelate's own window argument: OpenCV multiplies
            # its inputs by the window in place, and they are images shared between pairs.
            window = cv2.createHanningWindow(map_img.shape[::-1], cv2.CV_32F)
            map_img, live_img = map_img * window, live_img * window
        (dx, _dy), response = cv2.phaseCorrelate(map_img, live_img)
        if not np.isfinite(dx) or response < self.min_response:
            return Estimate.none(f"peak response {response:.3f} < {self.min_response}", score=float(response))
        # phaseCorrelate(a, b) returns the translation that maps a onto b: x_b - x_a.
        return Estimate(shift=float(dx), score=float(response), confidence=float(np.clip(response, 0.0, 1.0)))


METHODS.register("phase-correlation", Preset.of("phase-correlation", PhaseCorrelation, family="correlation"))
