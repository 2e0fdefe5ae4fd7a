"""AGAST corners + BRIEF descriptor: BearNav's default features.

``bearnav`` reproduces BearNav's image-alignment settings: 500 keypoints by an adaptive
(searched) threshold, ratio test 0.7 without cross-check, ``|dy| < 50``, 41 bins of 20 px,
inliers within 30 px of the peak, and no estimate below 3 inliers. BearNav reports
``x_map - x_live``; tralign returns ``x_live - x_map`` as everywhere else.
"""

from tralign.methods import METHODS
from tralign.methods.features.presets import THESIS, feature_preset

METHODS.register("agast-brief", feature_preset("agast-brief", detector="agast", descriptor="brief", **THESIS))
METHODS.register(
    "bearnav",
    feature_preset(
        "bearnav",
        detector="agast",
        descriptor="brief",
        n_features=500,
        selection="threshold",
        cross_check=False,
        ratio=0.7,
        max_dy=50.0,
        bin_width=20.0,
        vote_range=410.0,
        n_offsets=1,
        inlier_radius=30.0,
        min_inliers=3,
    ),
)
