"""KAZE (nonlinear scale space, float descriptor, L2)."""

from tralign.methods import METHODS
from tralign.methods.features.presets import THESIS, feature_preset

METHODS.register("kaze", feature_preset("kaze", detector="kaze", descriptor="kaze", **THESIS))
