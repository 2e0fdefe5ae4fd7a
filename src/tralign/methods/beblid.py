"""ORB keypoints + the learned binary descriptors OpenCV ships (BEBLID, TEBLID)."""

from tralign.methods import METHODS
from tralign.methods.features.presets import THESIS, feature_preset

METHODS.register("beblid", feature_preset("beblid", detector="orb", descriptor="beblid", **THESIS))
METHODS.register("teblid", feature_preset("teblid", detector="orb", descriptor="teblid", **THESIS))
