"""AKAZE (accelerated KAZE, binary MLDB descriptor, Hamming)."""

from tralign.methods import METHODS
from tralign.methods.features.presets import THESIS, feature_preset

METHODS.register("akaze", feature_preset("akaze", detector="akaze", descriptor="akaze", **THESIS))
