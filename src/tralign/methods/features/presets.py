"""The presets of the feature-matching aligners: :func:`feature_preset` (classic detectors and
descriptors), :func:`learned_preset` (a learned network), and the shared preset families.

A preset file states only what is specific to it: ``feature_preset("sift", detector="sift",
descriptor="sift", **THESIS)``. The aligner a preset builds is imported only when it is built
(it imports cv2), so listing the methods does not.
"""

from __future__ import annotations

import typing
from dataclasses import asdict, fields, replace
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.methods.features.config import FeatureConfig, LearnedOptions
from tralign.methods.features.networks import check_available
from tralign.methods.preset import Preset

if TYPE_CHECKING:
    from tralign.methods.features.aligner import FeatureAligner
    from tralign.methods.features.learned import LearnedFeatureAligner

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


_OPTION_NAMES = {f.name for f in fields(LearnedOptions)}
#: what a learned preset's spec values are converted to: a feature config's fields and the options
LEARNED_TYPES = {**FEATURE_TYPES, **typing.get_type_hints(LearnedOptions)}
#: FeatureConfig fields of the classic detectors and descriptors, which a learned network replaces
_CLASSIC_ONLY = {"detector", "descriptor", "upright", "selection", "native_limit", "surf_backend", "comparisons"}


def not_applicable(network: str, matcher: str) -> set[str]:
    """The parameters that would change nothing for this network and matcher (a spec may not set them)."""
    skip = _CLASSIC_ONLY | {"network", "matcher"}
    if matcher == "lightglue":
        skip |= {"ratio", "cross_check", "ratio_apart"}  # nearest-neighbour matching's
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
