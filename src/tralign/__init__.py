"""tralign: image alignment for visual teach-and-repeat navigation, and its honest evaluation.

Sign convention everywhere: a shift is ``x_live - x_map`` in pixels of the images as given
(positive: the scene moved right in the live image).

>>> import tralign
>>> est = tralign.align(map_img, live_img, method="sift")   # doctest: +SKIP
>>> est.shift, est.n_inliers                                 # doctest: +SKIP

In a robot's loop (map prepared once, one call per frame; see ``tralign.api``):

>>> a = tralign.load_method("star-brief")                    # doctest: +SKIP
>>> a.set_map(map_img); est = a.align(live_img)               # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from tralign.types import Estimate, ImageRef, Pair, finite_estimate

if TYPE_CHECKING:
    import numpy as np

    from tralign.api import Map, StreamingAligner, load_method
    from tralign.methods.base import Aligner as MethodAligner

#: imported on first use (PEP 562): ``tralign.api`` imports numpy, and ``tralign list`` or
#: ``tralign --help`` (whose modules import ``tralign.*``, so this file) need none of it
_FROM_API = ("Map", "StreamingAligner", "load_method")


def __getattr__(name: str) -> Any:
    if name in _FROM_API:
        return getattr(importlib.import_module("tralign.api"), name)
    if name == "api":  # as before, when this file imported it
        return importlib.import_module("tralign.api")
    raise AttributeError(f"module 'tralign' has no attribute {name!r}")


__version__ = "0.1.0"


@lru_cache(maxsize=16)
def get_method(spec: str) -> MethodAligner:
    """The aligner named by ``spec`` (see ``tralign list``), built once and cached."""
    from tralign.methods import make_method

    return make_method(spec)


def align(map_img: np.ndarray, live_img: np.ndarray, method: str = "sift") -> Estimate:
    """Estimate the shift ``x_live - x_map`` (pixels) between two images with one call.

    Both images must be uint8 grayscale or BGR of the same size (checked here, with a clear
    :class:`~tralign.errors.DataError` otherwise; see ``tralign.api``).
    """
    from tralign.api import _for_method, check_image, check_same_size
    from tralign.methods import check_spec

    check_spec(method)  # before get_method's cache, which needs a hashable key
    map_img, live_img = check_image(map_img, "map image"), check_image(live_img, "live image")
    check_same_size(map_img.shape, live_img.shape)
    aligner = get_method(method)
    # a NaN or infinite shift is "no estimate", as in an evaluation and in StreamingAligner.align
    return finite_estimate(aligner.align(_for_method(map_img, aligner.color), _for_method(live_img, aligner.color)))


__all__ = ["Estimate", "ImageRef", "Map", "Pair", "StreamingAligner", "__version__", "align", "get_method", "load_method"]
