"""BRISK (binary, Hamming)."""

from tralign.methods import METHODS
from tralign.methods.features.presets import GRIEF, THESIS, feature_preset

METHODS.register("brisk", feature_preset("brisk", detector="brisk", descriptor="brisk", **THESIS))
METHODS.register("grief-brisk", feature_preset("grief-brisk", detector="brisk", descriptor="brisk", **GRIEF))
