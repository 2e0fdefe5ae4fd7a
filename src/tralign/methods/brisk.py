"""BRISK (binary, Hamming)."""

from tralign.methods.features import GRIEF, THESIS, feature_preset
from tralign.registry import METHODS

METHODS.register("brisk", feature_preset("brisk", detector="brisk", descriptor="brisk", **THESIS))
METHODS.register("grief-brisk", feature_preset("grief-brisk", detector="brisk", descriptor="brisk", **GRIEF))
