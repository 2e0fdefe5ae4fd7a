"""Per-pixel maps that say where features are worth keeping (thesis §3.2).

Two generators, both returning ``float32`` arrays of the image's height and width with
values in ``[0, 1]``:

* :func:`~tralign.heatmaps.sky.sky_mask` — the gradient-based sky detector of Shen & Wang
  (2013): ``0`` = sky, ``1`` = the rest; all ones when the image has no sky;
* :func:`~tralign.heatmaps.selective_search.selective_search_map` — the per-pixel density
  of Selective Search boxes, optionally blurred, normalised to ``[0, 1]``; the boxes are
  cached on disk (:mod:`tralign.heatmaps.cache`) because they cost about half a second.

:mod:`tralign.methods.masked` applies either map to any feature aligner (``sift+sky``).
"""

from tralign.heatmaps.selective_search import SelectiveSearchConfig, density_map, selective_search_boxes, selective_search_map
from tralign.heatmaps.sky import SkyConfig, SkyResult, detect_sky, sky_mask

__all__ = [
    "SelectiveSearchConfig",
    "SkyConfig",
    "SkyResult",
    "density_map",
    "detect_sky",
    "selective_search_boxes",
    "selective_search_map",
    "sky_mask",
]
