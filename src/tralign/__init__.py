"""tralign: image alignment for visual teach-and-repeat navigation, and its honest evaluation.

Sign convention everywhere: a shift is ``x_live - x_map`` in pixels of the images as given
(positive: the scene moved right in the live image).

>>> import tralign
>>> est = tralign.align(map_img, live_img, method="sift")   # doctest: +SKIP
>>> est.shift, est.n_inliers                                 # doctest: +SKIP
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

from tralign.types import Estimate, ImageRef, Pair

if TYPE_CHECKING:
    import numpy as np

    from tralign.methods.base import Aligner

__version__ = "0.1.0"


@lru_cache(maxsize=16)
def get_method(spec: str) -> "Aligner":
    """The aligner named by ``spec`` (see ``tralign list``), built once and cached."""
    from tralign.methods import make_method

    return make_method(spec)


def align(map_img: "np.ndarray", live_img: "np.ndarray", method: str = "sift") -> Estimate:
    """Estimate the shift ``x_live - x_map`` (pixels) between two images with one call."""
    return get_method(method).align(map_img, live_img)


__all__ = ["Estimate", "ImageRef", "Pair", "align", "get_method", "__version__"]
