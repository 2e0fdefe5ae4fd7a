"""KAZE (nonlinear scale space, float descriptor, L2)."""

from tralign.methods.features import THESIS, feature_preset
from tralign.registry import METHODS

METHODS.register("kaze", feature_preset("kaze", detector="kaze", descriptor="kaze", **THESIS))
