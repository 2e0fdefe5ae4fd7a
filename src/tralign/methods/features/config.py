"""The knobs of the feature-matching aligner (:class:`FeatureConfig`) and what a learned one adds
(:class:`LearnedOptions`). The presets made of them, and the preset families, are in
:mod:`tralign.methods.features.presets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tralign.errors import ConfigError
from tralign.methods.features.networks import NETWORKS

ESTIMATORS = ("vote", "weighted", "median", "trimmed")
#: the most histogram bins (over all offsets) a vote may build; GRIEF's protocol uses 20 x 100
MAX_VOTE_CELLS = 10**6
MATCHERS = ("mnn", "lightglue")


@dataclass(frozen=True)
class FeatureConfig:
    """Every knob of the feature-matching aligner; presets are instances of this."""

    detector: str
    descriptor: str
    n_features: int = 500
    selection: str = "response"  # "response" | "threshold"
    upright: bool = False
    native_limit: bool = False  # let the detector pick its own n_features (ORB's per-level quota)
    surf_backend: str = "auto"  # "auto" | "mahotas" | "opencv"
    comparisons: str | None = None  # descriptor "grief": a comparisons file, a shipped name, or "brief"
    # set: the image is resized to this many px wide (INTER_AREA down, INTER_LINEAR up) before detection and
    # description, keypoints and the shift map back to pixels of the image as given, and max_dy, bin_width,
    # vote_range (and inlier_radius) are in pixels of that reference width: STAR's 45 px detector and BRIEF's 48 px
    # patch see the scene at one size from every camera. None: the image as given. (The learned aligners'
    # reference_width is LearnedOptions', which resizes the network's input only: their gate and vote stay in
    # pixels of the image as given.)
    reference_width: float | None = None
    # set: max_dy is in pixels of an image this many px high, the gate |dy| < max_dy x height / reference_height in
    # pixels of the image as given: a vertical length follows the height (GRIEF's 100 px was set for the 384 px high
    # data sets, 36 px of their scene on a 1080 px high view of it). None: max_dy in pixels of the image as given.
    # Horizontal lengths (bin_width, vote_range) are not changed by it.
    reference_height: float | None = None
    # matching
    cross_check: bool = True
    ratio: float | None = None  # Lowe's ratio test on the 2 nearest neighbours; 1.0 rejects ties only
    max_dy: float = 50.0  # matches with |dy| >= max_dy are dropped
    # voting
    bin_width: float = 20.0
    vote_range: float = 1000.0
    n_offsets: int = 1
    inlier_radius: float | None = None
    min_matches: int = 1  # fewer matches after gating -> no estimate
    min_inliers: int = 1  # fewer votes for the winner -> no estimate

    def __post_init__(self) -> None:
        if self.selection not in ("response", "threshold"):
            raise ConfigError(f"selection must be 'response' or 'threshold', not {self.selection!r}")
        if self.n_features < 1:
            raise ConfigError("n_features must be >= 1")
        if self.bin_width <= 0 or self.vote_range <= 0 or self.n_offsets < 1:
            raise ConfigError("bin_width and vote_range must be > 0 and n_offsets >= 1")
        # The vote builds every offset's histogram at once: vote_range=1e308 overflowed it (an OverflowError on every
        # pair) and bin_width=1e-9 asked for 14.6 TiB (a MemoryError on every pair), which evaluate recorded as a
        # "no estimate" per pair instead of refusing the spec.
        cells = self.n_offsets * 2 * self.vote_range / self.bin_width
        if not cells <= MAX_VOTE_CELLS:
            raise ConfigError(
                f"n_offsets * 2 * vote_range / bin_width is {cells:.3g} histogram bins, more than {MAX_VOTE_CELLS:.0e}: "
                "widen bin_width or narrow vote_range or n_offsets"
            )
        if self.ratio is not None and not 0 < self.ratio <= 1:
            raise ConfigError("ratio must be in (0, 1]")
        ref = self.reference_width
        if ref is not None and (isinstance(ref, bool) or not isinstance(ref, (int, float)) or not math.isfinite(ref) or ref < 32):
            raise ConfigError(f"reference_width must be a finite number of px >= 32 (or none), not {ref!r}")
        ref_h = self.reference_height
        if ref_h is not None and (
            isinstance(ref_h, bool) or not isinstance(ref_h, (int, float)) or not math.isfinite(ref_h) or ref_h < 32
        ):
            raise ConfigError(f"reference_height must be a finite number of px >= 32 (or none), not {ref_h!r}")
        if ref_h is not None and ref is not None:
            # with reference_width the gate is already in the resized copy's pixels: two scales for one length
            raise ConfigError("reference_height and reference_width (the gate in the resized copy's pixels) exclude each other")
        if self.comparisons is not None and self.descriptor != "grief":
            # only the grief descriptor reads them: star-brief:comparisons=my-evolved ran plain BRIEF without a word
            raise ConfigError(
                f"comparisons={self.comparisons} is read by descriptor=grief only, not descriptor={self.descriptor} "
                "(evolved comparisons run as star-grief:comparisons=... or grief-star-grief:comparisons=...)"
            )


@dataclass(frozen=True)
class LearnedOptions:
    """What a learned aligner adds to :class:`FeatureConfig` (which holds top-N, gate and vote)."""

    network: str = "xfeat"
    matcher: str = "mnn"
    scale: float = 1.0  # the network sees the image resized by this factor; keypoints map back
    # set: scale is for images this many px wide, and an image of another width is resized by scale x this / its width
    # (the network's input keeps its width in px across cameras); None: scale as given
    reference_width: float | None = None
    estimator: str = "vote"
    filter_threshold: float = 0.1  # LightGlue's filter threshold on match probability (min_confidence= is the generic abstention)
    detection_threshold: float = 0.05  # XFeat's keypoint threshold (its default)
    runtime: str = "torch"  # what runs the network: torch (eager) or, for XFeat, onnx (onnxruntime: ~2x faster, not identical)
    adapter: str | None = None  # a residual linear map on the descriptors (methods/features/adapter.py); None: none
    # > 0, with the feature config's ratio: the ratio test's second neighbour is the nearest live keypoint more than this
    # many network-input px from the best one. XFeat reads its descriptors off a 1/8 grid, so keypoints within a cell or
    # two of each other describe one patch: OpenCV's test (0, any other keypoint) compares a match with its own
    # neighbour and kept 4-6 of ~200 matches per pair at night (docs/night.md, "A stricter match filter").
    ratio_apart: float = 0.0

    def __post_init__(self) -> None:
        if self.network not in NETWORKS:
            raise ConfigError(f"network must be one of {', '.join(NETWORKS)}, not {self.network!r}")
        if self.matcher not in MATCHERS:
            raise ConfigError(f"matcher must be one of {', '.join(MATCHERS)}, not {self.matcher!r}")
        if self.estimator not in ESTIMATORS:
            raise ConfigError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {self.estimator!r}")
        for name in ("scale", "filter_threshold", "detection_threshold", "ratio_apart"):
            value = getattr(self, name)
            # a spec's text is converted (LEARNED_TYPES) but NaN, inf and a bool are numbers too, and LearnedOptions
            # is built directly as well: text reached XFeat's NMS as a UFuncTypeError, NaN found no keypoint and
            # said only "0 matches"
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{name} must be a finite number, not {value!r}")
        if not 0.05 <= self.scale <= 4:
            raise ConfigError(f"scale must be in [0.05, 4], not {self.scale}")
        ref = self.reference_width
        if ref is not None and (isinstance(ref, bool) or not isinstance(ref, (int, float)) or not math.isfinite(ref) or ref < 32):
            raise ConfigError(f"reference_width must be a finite number of px >= 32 (or none), not {ref!r}")
        if not 0 <= self.filter_threshold < 1:
            raise ConfigError("filter_threshold must be in [0, 1)")
        if not 0 <= self.detection_threshold < 1:  # XFeat's keypoint heat map is in [0, 1]: 1 or more finds none
            raise ConfigError(f"detection_threshold must be in [0, 1), not {self.detection_threshold}")
        if self.ratio_apart < 0:
            raise ConfigError(f"ratio_apart must be >= 0 network-input px, not {self.ratio_apart}")
        if self.ratio_apart > 0 and self.matcher != "mnn":
            raise ConfigError("ratio_apart changes the nearest-neighbour ratio test; LightGlue has none")
        if self.adapter is not None and self.matcher != "mnn":
            raise ConfigError("adapter= changes the descriptors nearest-neighbour matching compares; LightGlue takes its own")
        if self.runtime not in NETWORKS[self.network].runtimes:
            raise ConfigError(
                f"runtime of {self.network} must be one of {', '.join(NETWORKS[self.network].runtimes)}, not {self.runtime!r}"
            )
