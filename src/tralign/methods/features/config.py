"""The knobs of the feature-matching aligner (:class:`FeatureConfig`), what a learned one adds
(:class:`LearnedOptions`), and the preset families.

A preset file states only what is specific to it: ``feature_preset("sift", detector="sift",
descriptor="sift", **THESIS)``.
"""

from __future__ import annotations

import math
import typing
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.methods.features.networks import NETWORKS, check_available
from tralign.methods.preset import Preset

if TYPE_CHECKING:
    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.features.learned import LearnedFeatureAligner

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
        if self.comparisons is not None and self.descriptor != "grief":
            # only the grief descriptor reads them: star-brief:comparisons=my-evolved ran plain BRIEF without a word
            raise ConfigError(
                f"comparisons={self.comparisons} is read by descriptor=grief only, not descriptor={self.descriptor} "
                "(evolved comparisons run as star-grief:comparisons=... or grief-star-grief:comparisons=...)"
            )


#: FeatureConfig's field types: spec values for feature and learned presets are converted to them
FEATURE_TYPES = typing.get_type_hints(FeatureConfig)


def feature_preset(name: str, doc: str = "", **params: Any) -> Preset:
    """The preset ``name`` of a feature aligner with these :class:`FeatureConfig` fields; a spec's
    parameters replace fields (``sift:n_features=1000``)."""
    base = FeatureConfig(**params)

    def build(**overrides: Any) -> FeatureAligner:
        from tralign.methods.features.aligner import FeatureAligner  # cv2 is imported when a method is built

        unknown = set(overrides) - set(asdict(base))
        if unknown:
            raise ConfigError(f"{name}: unknown parameter(s) {', '.join(sorted(unknown))}; known: {', '.join(asdict(base))}")
        return FeatureAligner(name, replace(base, **overrides))

    doc = doc or f"{base.detector.upper()}/{base.descriptor.upper()} feature matching, N={base.n_features}"
    return Preset(name, build, doc=doc, defaults=asdict(base), param_types=FEATURE_TYPES, family="features")


# Shared preset families, so each method file states only what is specific to it.
THESIS: dict[str, Any] = dict(
    n_features=500, cross_check=True, ratio=None, max_dy=50.0, bin_width=20.0, vote_range=1000.0, n_offsets=1
)
GRIEF: dict[str, Any] = dict(
    n_features=1600, upright=True, cross_check=True, ratio=1.0, max_dy=100.0, bin_width=20.0, vote_range=1000.0, n_offsets=20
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

    def __post_init__(self) -> None:
        if self.network not in NETWORKS:
            raise ConfigError(f"network must be one of {', '.join(NETWORKS)}, not {self.network!r}")
        if self.matcher not in MATCHERS:
            raise ConfigError(f"matcher must be one of {', '.join(MATCHERS)}, not {self.matcher!r}")
        if self.estimator not in ESTIMATORS:
            raise ConfigError(f"estimator must be one of {', '.join(ESTIMATORS)}, not {self.estimator!r}")
        for name in ("scale", "filter_threshold", "detection_threshold"):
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
        if self.adapter is not None and self.matcher != "mnn":
            raise ConfigError("adapter= changes the descriptors nearest-neighbour matching compares; LightGlue takes its own")
        if self.runtime not in NETWORKS[self.network].runtimes:
            raise ConfigError(
                f"runtime of {self.network} must be one of {', '.join(NETWORKS[self.network].runtimes)}, not {self.runtime!r}"
            )


_OPTION_NAMES = {f.name for f in fields(LearnedOptions)}
#: what a learned preset's spec values are converted to: a feature config's fields and the options
LEARNED_TYPES = {**FEATURE_TYPES, **typing.get_type_hints(LearnedOptions)}
#: FeatureConfig fields of the classic detectors and descriptors, which a learned network replaces
_CLASSIC_ONLY = {"detector", "descriptor", "upright", "selection", "native_limit", "surf_backend", "comparisons"}


def not_applicable(network: str, matcher: str) -> set[str]:
    """The parameters that would change nothing for this network and matcher (a spec may not set them)."""
    skip = _CLASSIC_ONLY | {"network", "matcher"}
    if matcher == "lightglue":
        skip |= {"ratio", "cross_check"}  # nearest-neighbour matching's
    else:
        skip.add("filter_threshold")  # LightGlue's
    if network != "xfeat":
        skip.add("detection_threshold")  # ALIKED and DISK keep their n_features strongest
    return skip


def learned_preset(name: str, doc: str, options: dict[str, Any], slow: bool = False, **params: Any) -> Preset:
    """The preset ``name`` of a learned feature aligner; a spec's parameters replace fields of the
    feature config or the options. ``slow`` marks a network too slow on a CPU for the fast test
    suite (seconds per image)."""
    base = FeatureConfig(detector=options["network"], descriptor=options["matcher"], **params)
    base_options = LearnedOptions(**options)
    skip = not_applicable(base_options.network, base_options.matcher)
    known = (set(asdict(base)) | _OPTION_NAMES) - skip

    def build(**overrides: Any) -> LearnedFeatureAligner:
        from tralign.methods.features.learned import LearnedFeatureAligner  # cv2 and the network on build

        # accepted, these ran unchanged under another cache key (xfeat-lighterglue:ratio=0.5, aliked:detection_threshold=0.9)
        ignored = set(overrides) & skip
        if ignored:
            raise ConfigError(
                f"{name}: {', '.join(sorted(ignored))} would change nothing for {base_options.network} + "
                f"{base_options.matcher}; its parameters: {', '.join(sorted(known))}"
            )
        unknown = set(overrides) - known
        if unknown:
            raise ConfigError(f"{name}: unknown parameter(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
        cfg = replace(base, **{k: v for k, v in overrides.items() if k not in _OPTION_NAMES})
        opts = replace(base_options, **{k: v for k, v in overrides.items() if k in _OPTION_NAMES})
        return LearnedFeatureAligner(name, cfg, opts)

    return Preset(
        name,
        build,
        doc=doc,
        defaults={k: v for k, v in {**asdict(base), **asdict(base_options)}.items() if k in known},
        # the options too: detection_threshold=abc was kept as text and failed at the first image (a numpy
        # UFuncTypeError), scale=abc said "'<=' not supported between instances of 'float' and 'str'"
        param_types=LEARNED_TYPES,
        check=lambda: check_available(base_options.network, base_options.matcher),
        slow=slow,
        family="learned",
    )


def families(top_n_grief: int = 1600, top_n_thesis: int = 500) -> tuple[dict[str, Any], dict[str, Any]]:
    """The classic preset families, with the learned descriptors' own needs: upright does not
    apply, and the ratio test of GRIEF's family (1.0 = ties rejected) is kept."""
    grief = {**GRIEF, "n_features": top_n_grief, "upright": False}
    thesis = {**THESIS, "n_features": top_n_thesis}
    return grief, thesis
