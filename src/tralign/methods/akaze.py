"""AKAZE (accelerated KAZE, binary MLDB descriptor, Hamming)."""

from tralign.methods.features import THESIS, feature_preset
from tralign.registry import METHODS

METHODS.register("akaze", feature_preset("akaze", detector="akaze", descriptor="akaze", **THESIS))
