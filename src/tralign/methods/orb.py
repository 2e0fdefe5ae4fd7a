"""ORB (oriented FAST + rotated BRIEF, binary, Hamming)."""

from tralign.methods import METHODS
from tralign.methods.features.presets import GRIEF, THESIS, feature_preset

METHODS.register("orb", feature_preset("orb", detector="orb", descriptor="orb", **THESIS))
# GRIEF's tool lets ORB cap itself at N (per pyramid level) and keeps its order.
METHODS.register("grief-orb", feature_preset("grief-orb", detector="orb", descriptor="orb", native_limit=True, **GRIEF))
