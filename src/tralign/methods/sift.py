"""SIFT detector + SIFT descriptor (float, L2)."""

from tralign.methods import METHODS
from tralign.methods.features.presets import GRIEF, THESIS, feature_preset

METHODS.register("sift", feature_preset("sift", detector="sift", descriptor="sift", **THESIS))
# The paper's SIFT/SIFT row keeps SIFT's orientation; GRIEF's tool calls that `norm-sift`.
METHODS.register("grief-sift", feature_preset("grief-sift", detector="sift", descriptor="sift", **{**GRIEF, "upright": False}))
METHODS.register("grief-usift", feature_preset("grief-usift", detector="sift", descriptor="sift", **GRIEF))
