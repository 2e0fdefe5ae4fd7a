"""STAR detector + GRIEF descriptor (BRIEF with evolved comparisons; binary, Hamming).

Shifts are ``x_live - x_map`` in pixels of the images as given (positive: the scene moved
right in the live image).

The default comparisons were evolved on Michigan only (``src/tralign/models/grief-michigan``,
made by ``tralign evolve``): report these presets on Stromovka or other unseen data, and on
Michigan use ``comparisons=grief-stromovka`` (evolved on Stromovka only). ``comparisons=FILE``
takes any GRIEF-format file (``x1 y1 x2 y2`` per line, e.g. the published GRIEF pattern);
``comparisons=brief`` gives OpenCV's BRIEF pattern (then the method equals ``star-brief``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

from tralign.methods import METHODS
from tralign.methods.features.presets import GRIEF, THESIS, feature_preset
from tralign.methods.preset import Preset

if TYPE_CHECKING:
    from tralign.methods.features.aligner import GriefAligner

DEFAULT_COMPARISONS = "grief-michigan"


def _preset(name: str, family: dict[str, Any], doc: str) -> Preset:
    base = feature_preset(name, detector="star", descriptor="grief", comparisons=DEFAULT_COMPARISONS, **family)

    def build(**overrides: Any) -> GriefAligner:
        from tralign.methods.features.aligner import GriefAligner
        from tralign.methods.features.grief import load_comparisons

        cfg = base.build(**overrides).feature_config
        load_comparisons(cfg.comparisons or "")  # a bad file fails now, not on every image
        return GriefAligner(name, cfg)

    return replace(base, build=build, doc=doc)


_TRAINED = "comparisons evolved on Michigan only: do not report it on Michigan (there: comparisons=grief-stromovka)"
METHODS.register("star-grief", _preset("star-grief", THESIS, f"STAR/GRIEF, thesis-like family, N=500 ({_TRAINED})"))
METHODS.register("grief-star-grief", _preset("grief-star-grief", GRIEF, f"STAR/GRIEF, GRIEF protocol, N=1600 ({_TRAINED})"))
