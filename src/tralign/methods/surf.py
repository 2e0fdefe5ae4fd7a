"""SURF detector + descriptor: mahotas's pure-Python-installable SURF by default, OpenCV's
nonfree SURF when the installed cv2 was built with it (``surf_backend=auto``). The
estimate's ``info["backend"]`` says which one ran."""

from tralign.methods import METHODS
from tralign.methods.features.presets import GRIEF, THESIS, feature_preset

METHODS.register("surf", feature_preset("surf", detector="surf", descriptor="surf", **THESIS))
# mahotas cannot compute upright descriptors, so the GRIEF preset is oriented there.
METHODS.register("grief-surf", feature_preset("grief-surf", detector="surf", descriptor="surf", **GRIEF))
