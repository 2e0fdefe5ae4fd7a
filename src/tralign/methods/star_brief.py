"""STAR (CenSurE) detector + BRIEF descriptor (binary, Hamming): GRIEF's baseline."""

from tralign.methods import METHODS
from tralign.methods.features.presets import GRIEF, THESIS, feature_preset

METHODS.register("star-brief", feature_preset("star-brief", detector="star", descriptor="brief", **THESIS))
METHODS.register("grief-star-brief", feature_preset("grief-star-brief", detector="star", descriptor="brief", **GRIEF))
