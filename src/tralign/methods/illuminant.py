"""The illumination-invariant colour transform of lighting-robust VT&R as a modifier: ``+illuminv``.

``I = log(G) - a log(B) - (1 - a) log(R)`` (W. Maddern et al., "Illumination invariant imaging:
applications in robust vision-based localisation, mapping and classification for autonomous
vehicles", ICRA-W 2014; C. McManus et al., "Shady dealings: robust, long-term visual localisation
using illumination invariance", ICRA 2014). For a camera with narrow-band channels at peak
wavelengths ``l_B < l_G < l_R`` and a Planckian (black-body) illuminant, ``a`` solving
``1 / l_G = a / l_B + (1 - a) / l_R`` cancels the illuminant's colour temperature; since the
coefficients sum to 0, a change of light *intensity* (exposure, gain, shadow depth, a torch's
fall-off) cancels for any ``a``. ``a`` is therefore a property of the camera, chosen here on one
data set and reported on the other.

What it cannot undo: anything that changes chromaticity other than a Planckian illuminant, such
as sensor noise in dark pixels (the log of a few photons is mostly noise), clipped highlights,
or a camera that suppresses colour in low light (tralign's synthetic ``night`` mixes up to
54 % of each pixel's grey into its colour channels, so the invariant image loses contrast there).

The image is computed on the BGR pixels as given (JPEG, gamma-encoded: ``log`` of an encoded value
is ``log`` of the linear value divided by the gamma, up to the sRGB toe, so the invariance holds
for the encoded values too), offset by half a grey level to keep ``log`` finite, and stretched
to 0..255 between its 1st and 99th percentiles. ``mix`` blends it with the grey image
(``(1 - mix) gray + mix invariant``, ``mix=0``: the grey image computed from colour, a control).
The method loads colour images; the aligner inside gets the one-channel result. Pixel values only
change, so the shift keeps tralign's convention ``x_live - x_map`` in pixels of the images as given.
"""

from __future__ import annotations

import numpy as np

from tralign.errors import ConfigError
from tralign.methods import MODIFIERS
from tralign.methods.base import Aligner
from tralign.methods.photometric import PreprocessedAligner, Transform


def invariant_image(bgr: np.ndarray, a: float) -> np.ndarray:
    """The float32 invariant ``log(G) - a log(B) - (1 - a) log(R)`` of a uint8 BGR image."""
    if bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ConfigError(f"the illumination-invariant image needs a BGR colour image, not shape {bgr.shape}")
    logs = np.log((bgr.astype(np.float32) + 0.5) / 256.0)
    return logs[..., 1] - a * logs[..., 0] - (1.0 - a) * logs[..., 2]


def stretch(values: np.ndarray, low: float = 1.0, high: float = 99.0) -> np.ndarray:
    lo, hi = np.percentile(values, [low, high])
    if not hi > lo:
        return np.full(values.shape, 128, np.uint8)
    return np.clip(np.rint((values - lo) * (255.0 / (hi - lo))), 0, 255).astype(np.uint8)


def illuminv_transform(a: float, mix: float) -> Transform:
    def fn(img: np.ndarray) -> np.ndarray:
        import cv2

        if img.ndim == 2:
            raise ConfigError("+illuminv needs colour images; this image is grey")
        gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if mix == 0.0:
            return gray
        inv = stretch(invariant_image(img, a))
        if mix == 1.0:
            return inv
        return np.clip(np.rint((1.0 - mix) * gray.astype(np.float32) + mix * inv), 0, 255).astype(np.uint8)

    return fn


def illuminv_modifier(aligner: Aligner, a: float = 0.48, mix: float = 1.0) -> PreprocessedAligner:
    """Illumination-invariant image log(G) - a log(B) - (1-a) log(R) (Maddern et al. 2014); mix blends it with grey."""
    a, mix = float(a), float(mix)
    if not 0.0 <= a <= 1.0 or not 0.0 <= mix <= 1.0:
        raise ConfigError(f"+illuminv: a and mix must be in [0, 1], not a={a}, mix={mix}")
    return PreprocessedAligner(aligner, "illuminv", illuminv_transform(a, mix), {"a": a, "mix": mix}, color=True)


MODIFIERS.register("illuminv", illuminv_modifier)
