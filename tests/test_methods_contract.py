"""Every registered aligner recovers a known synthetic shift in both directions."""

from __future__ import annotations

import re

import pytest

from conftest import shifted_pair, textured_image
from tralign.methods import METHODS


def _slow(name: str) -> bool:
    return getattr(METHODS.get(name), "slow", False)


def _case(name: str) -> object:
    # methods whose networks take seconds per image on a CPU (ALIKED, DISK) run with -m slow
    return pytest.param(name, marks=pytest.mark.slow) if _slow(name) else name


@pytest.fixture(scope="module")
def small_texture():
    """The texture at the same scale (same blob sizes), half its height: a slow network's pairs
    are 512 x 192 crops instead of 1024 x 384, about 2x quicker; the shifts stay well inside."""
    return textured_image(width=700, height=192)


@pytest.mark.parametrize("name", [_case(name) for name in METHODS.names()])
def test_every_method_recovers_a_known_shift(name, texture, small_texture):
    from tralign.methods import make_method

    try:
        aligner = make_method(name)
    except ImportError as err:  # an optional dependency (e.g. a pretrained-weights package)
        pytest.skip(f"{name}: {err}")
    base, width = (small_texture, 512) if _slow(name) else (texture, 1024)
    for shift in (-37, 23):
        map_img, live_img = shifted_pair(shift, width=width, base=base)
        estimate = aligner.align(map_img, live_img)
        assert estimate.shift is not None, f"{name}: no estimate ({estimate.reason})"
        # a method whose curve is quantised coarsely may declare a wider sub-pixel tolerance
        tolerance = getattr(METHODS.get(name), "shift_tolerance_px", 2.0)
        assert estimate.shift == pytest.approx(shift, abs=tolerance), f"{name}: {estimate.shift} for {shift}"


def _dark_noisy(img):
    """Dark and noisy (mean ~0.1, noise 8 grey levels): what the night modifiers (+lit) act on."""
    import numpy as np

    noisy = img.astype(np.float32) * 0.2 + np.random.default_rng(0).normal(0.0, 8.0, img.shape)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def _modifier_names() -> list[str]:
    from tralign.methods import MODIFIERS

    return MODIFIERS.names()


@pytest.mark.parametrize("modifier", _modifier_names())
def test_every_modifier_keeps_the_sign_convention(modifier, texture):
    """Each registered modifier on STAR/BRIEF recovers known shifts, on a clean and on a dark noisy
    texture (colour, three differently structured channels, for a modifier that loads colour)."""
    import cv2
    import numpy as np

    from tralign.methods import make_method

    params = {"selsearch": ":cache=false"}.get(modifier, "")  # no box cache written by a test
    aligner = make_method(f"star-brief+{modifier}{params}")
    for base in (texture, _dark_noisy(texture)):
        if aligner.color:
            base = np.dstack([base, cv2.GaussianBlur(base, (0, 0), 3), 255 - base])
        for shift in (-37, 23):
            map_img, live_img = shifted_pair(shift, base=base)
            estimate = aligner.align(map_img, live_img)
            assert estimate.shift is not None, f"+{modifier}: no estimate ({estimate.reason})"
            assert estimate.shift == pytest.approx(shift, abs=2.0), f"+{modifier}: {estimate.shift} for {shift}"


#: (modifier, inner) pairs that refuse by design, with a ConfigError: +lit needs keypoints or a dense Siamese curve;
#: the heat-map modifiers need keypoints
NOT_APPLICABLE = {("lit", "ncc"), ("selsearch", "snn-xfeat"), ("selsearch", "ncc"), ("sky", "snn-xfeat"), ("sky", "ncc")}
#: one method of each other family (STAR/BRIEF, the classic features, is the test above's); the heat-map modifiers
#: also drop keypoints before matching, where a learned matcher reads its own copy of them
INNERS = ("xfeat", "xfeat-lighterglue", "snn-xfeat", "ncc")
EXTRA = {"selsearch": ":cache=false,stage=features", "sky": ":stage=features"}


@pytest.mark.parametrize("inner", INNERS)
@pytest.mark.parametrize("modifier", _modifier_names())
def test_every_modifier_on_every_family_keeps_the_sign_convention(modifier, inner, texture):
    import cv2
    import numpy as np

    from tralign.errors import ConfigError
    from tralign.methods import make_method

    spec = f"{inner}+{modifier}{EXTRA.get(modifier, '')}"
    try:
        aligner = make_method(spec)
    except ImportError as err:
        pytest.skip(f"{spec}: {err}")
    except ConfigError:
        assert (modifier, inner) in NOT_APPLICABLE, f"{spec} refused"
        return
    assert (modifier, inner) not in NOT_APPLICABLE, f"{spec} is built: take it out of NOT_APPLICABLE"
    base = _dark_noisy(texture) if modifier == "lit" else texture
    if aligner.color:
        base = np.dstack([base, cv2.GaussianBlur(base, (0, 0), 3), 255 - base])
    for shift in (-37, 23):
        estimate = aligner.align(*shifted_pair(shift, base=base))
        assert estimate.shift is not None, f"{spec}: no estimate ({estimate.reason})"
        tolerance = getattr(METHODS.get(inner), "shift_tolerance_px", 2.0)
        assert estimate.shift == pytest.approx(shift, abs=tolerance), f"{spec}: {estimate.shift} for {shift}"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("star-brief+abstain:min_confidence=abc", "+abstain: parameter min_confidence must be a number, not 'abc'"),
        ("star-brief+sky:threshold=abc", "+sky: parameter threshold must be a number, not 'abc'"),
        ("star-brief+selsearch:cache=maybe", "+selsearch: parameter cache must be true or false, not 'maybe'"),
        ("star-brief+selsearch:max_boxes=2.5", "+selsearch: parameter max_boxes must be an integer or none"),
        ("star-brief+lit:level=abc", "+lit: parameter level must be a number, not 'abc'"),
        ("star-brief+deglare:mask=maybe", "+deglare: parameter mask must be true or false, not 'maybe'"),
        ("star-brief+mimic:sat=abc", "+mimic: parameter sat must be an integer, not 'abc'"),
    ],
)
def test_a_modifiers_bad_value_is_a_config_error_naming_it(spec, message):
    """A modifier's values are converted to its declared types, as a method's are: before, ``min_confidence=abc``
    reached float() (a ValueError traceback), ``cache=maybe`` was kept as a truthy string and ``level=abc`` said
    "'<=' not supported between instances of 'int' and 'str'"."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError) as err:
        make_method(spec)
    assert message in str(err.value)


def test_a_modifiers_spec_values_take_its_declared_types():
    """``+sky:t_min=5`` is the default's 5.0, so the two record the same configuration (run metadata, caches)."""
    import json

    from tralign.methods import make_method

    sky = make_method("star-brief+sky:threshold=1,work_width=none")
    assert sky.threshold == 1.0 and sky.map_config["work_width"] is None
    same = [json.dumps(make_method(spec).config(), sort_keys=True) for spec in ("star-brief+sky:t_min=5", "star-brief+sky")]
    assert same[0] == same[1]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("fuse:members=star-brief|ncc,bin_width=abc", "fuse: parameter bin_width must be a number or none, not 'abc'"),
        ("fuse:members=star-brief|ncc,n_offsets=2.5", "fuse: parameter n_offsets must be an integer or none, not 2.5"),
        ("fuse:members=star-brief|ncc,inlier_radius=abc", "fuse: parameter inlier_radius must be a number or none"),
        ("fuse:members=star-brief|ncc,share_xfeat=maybe", "fuse: parameter share_xfeat must be true or false"),
        ("multi:inner=star-brief,k=abc", "multi: parameter k must be an integer, not 'abc'"),
        ("multi:inner=star-brief,neighbour_weight=abc", "multi: parameter neighbour_weight must be a number, not 'abc'"),
    ],
)
def test_a_fusions_bad_scalar_is_a_config_error_naming_it(spec, message):
    """fuse's and multi's scalars are converted as every method's are: before, bin_width=abc and k=abc were ValueError
    tracebacks, n_offsets=2.5 silently became 2 and inlier_radius=abc or share_xfeat=maybe were kept as text."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError) as err:
        make_method(spec)
    assert message in str(err.value)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("xfeat:detection_threshold=abc", "xfeat: parameter detection_threshold must be a number, not 'abc'"),
        ("grief-xfeat:scale=abc", "grief-xfeat: parameter scale must be a number, not 'abc'"),
        ("xfeat-lighterglue:filter_threshold=abc", "parameter filter_threshold must be a number, not 'abc'"),
        ("xfeat:scale=inf", "xfeat: parameter scale must be a finite number, not inf"),
    ],
)
def test_a_learned_options_bad_value_is_a_config_error_naming_it(spec, message):
    """A learned preset's options (scale, thresholds...) are converted as its feature config's fields are: before,
    detection_threshold=abc was kept as text and the first image failed with a numpy UFuncTypeError, and scale=abc
    said "'<=' not supported between instances of 'float' and 'str'". No network is built: the check comes first."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError) as err:
        make_method(spec)
    assert message in str(err.value)


@pytest.mark.parametrize(
    "spec", ["sift:max_dy=", "ncc:strip_width=", "sift:min_confidence=", "star-brief+abstain:min_confidence="]
)
def test_a_huge_integer_for_a_number_is_a_config_error(spec):
    """An integer of 400 digits given for a float parameter: float() raised OverflowError, a traceback."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError, match="must be a finite number, not an integer of 400 digits"):
        make_method(spec + "9" * 400)


@pytest.mark.parametrize("spec", ["xfeat", "xfeat-lighterglue"])
def test_xfeat_finds_a_shift_in_an_image_below_its_stride(spec, texture):
    """A 24 px high strip passes the API's 16 x 16 bound; at scale 1 XFeat got it as given, rounded its height down
    to a multiple of 32 px and divided by the 0 it got (ZeroDivisionError from tralign.align). It is now enlarged
    to 32 px a side, as at any other scale."""
    import tralign

    try:
        tralign.get_method(spec)
    except ImportError as err:
        pytest.skip(f"{spec}: {err}")
    for shift in (-20, 20):
        map_img, live_img = shifted_pair(shift, width=640, base=texture)
        estimate = tralign.align(map_img[100:124].copy(), live_img[100:124].copy(), method=spec)
        assert estimate.shift == pytest.approx(shift, abs=2.0), f"{spec}: {estimate.shift} ({estimate.reason}) for {shift}"


@pytest.mark.parametrize("spec", ["snn", "snn+lit", "snn+deglare:mask=true"])
def test_a_siamese_method_on_a_portrait_image_is_no_estimate(spec):
    """A 240 x 32 image (portrait: 12 px wide at the network's 96 px height) passes the API's bound; the small
    backbone's convolutions raised a RuntimeError ("Kernel size can't be greater than actual input size") before
    compare could say that no window fits. Now prepare skips the embedding and compare says it."""
    import numpy as np

    import tralign

    try:
        tralign.get_method(spec)
    except ImportError as err:  # torch is an extra
        pytest.skip(f"{spec}: {err}")
    img = np.random.default_rng(0).integers(0, 256, (240, 32), dtype=np.uint8)
    estimate = tralign.align(img, img, method=spec)
    assert estimate.shift is None and "too narrow" in estimate.reason


@pytest.mark.parametrize("spec", ["ncc", "phase-correlation", "snn", "snn-slide", "snn+lit", "snn-xfeat", "fuse"])
@pytest.mark.parametrize("level", [0, 128, 255])
def test_a_featureless_pair_is_no_estimate(spec, level):
    """Two images of one grey level (a lens cap, a blank or saturated frame) hold no shift. Before: ncc answered
    -x0 (the range's end) at score 1, phase-correlation 0 px at confidence 0.94 (grey) or half the width (black),
    snn -200 px at confidence 0.99, and fuse its Siamese member's guess; every feature method already said none."""
    import numpy as np

    import tralign

    try:
        tralign.get_method(spec)
    except ImportError as err:
        pytest.skip(f"{spec}: {err}")
    img = np.full((240, 320), level, np.uint8)
    estimate = tralign.align(img, img, method=spec)
    assert estimate.shift is None, f"{spec}: {estimate.shift} at confidence {estimate.confidence} on grey {level}"
    # one featureless side is enough: the other's texture has nothing to be found in
    textured = np.random.default_rng(0).integers(0, 256, img.shape, dtype=np.uint8)
    assert tralign.align(textured, img, method=spec).shift is None


@pytest.mark.parametrize(
    "spec",
    [
        "sift:n_features=800,n_features=500",
        "star-brief+abstain:min_confidence=0.5,min_confidence=0.9",
        "sift: ratio=0.8 ,ratio =0.7",
    ],
)
def test_a_parameter_given_twice_is_a_config_error(spec):
    """Before, the last value silently won (a user's first n_features was ignored)."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError, match="given twice"):
        make_method(spec)


def test_multis_inner_parameters_written_as_documented():
    """docs/experiences.md: the inner method's parameters with ';' (``inner=sift;n_features=800``). It was read as
    the method name 'sift,n_features=800' ("unknown method"); ``inner=sift:n_features=800;ratio=0.8`` worked."""
    from tralign.methods import make_method

    for spec in ("multi:inner=star-brief;n_features=800;ratio=0.8", "multi:inner=star-brief:n_features=800;ratio=0.8"):
        inner = make_method(spec).inner.config()
        assert (inner["n_features"], inner["ratio"]) == (800, 0.8), spec
    assert make_method("multi:inner=star-brief;n_features=800&abstain").inner_spec == "star-brief:n_features=800+abstain"


def test_a_methods_own_range_check_names_the_spec():
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    # with several -m, "n_features must be >= 1" alone does not say which method is wrong
    with pytest.raises(ConfigError, match=r"^sift:n_features=0: n_features must be >= 1"):
        make_method("sift:n_features=0")
    with pytest.raises(ConfigError, match=r"^fuse:members=sift:n_features=0\|orb: sift:n_features=0: "):
        make_method("fuse:members=sift:n_features=0|orb")


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("SIFT", "unknown method 'SIFT'; did you mean sift?"),
        ("GRIEF-STAR-BRIEF", "did you mean grief-star-brief"),
        ("star-brief+FLAT", "unknown method modifier 'FLAT'; did you mean flat?"),
    ],
)
def test_a_name_in_upper_case_gets_a_suggestion(spec, message):
    """'Sift' got "did you mean sift?" but 'SIFT' the list of all 38 methods: difflib compares characters as
    they are, and no upper-case letter matches."""
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    with pytest.raises(ConfigError) as err:
        make_method(spec)
    assert message in str(err.value)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("ncc:strip_widht=0.3", "ncc: unknown parameter strip_widht (did you mean strip_width?); known: strip_width,"),
        ("phase-correlation:foo=1", "phase-correlation: unknown parameter foo; known: window, min_response"),
        ("snn:sigm=2", "snn: unknown parameter sigm (did you mean sigma?)"),
        ("fuse:member=orb", "fuse: unknown parameter member (did you mean members?)"),
        ("multi:iner=sift", "multi: unknown parameter iner (did you mean inner?)"),
        ("sift:n_feature=100", "sift: unknown parameter n_feature (did you mean n_features?)"),
        ("xfeat:scle=0.5", "xfeat: unknown parameter scle (did you mean scale?)"),
        ("sift:min_confidnce=0.3", "(did you mean min_confidence?)"),
        ("star-brief+flat:windw=0.1", "+flat: unknown parameter windw (did you mean window?); known: window"),
        ("star-brief+abstain:min_conf=0.3", "+abstain: unknown parameter min_conf (did you mean min_confidence?)"),
        ("star-brief+sky:thresh=0.3", "+sky: unknown parameter thresh (did you mean threshold or n_thresholds?)"),
        ("sift:window=0.1", "sift: unknown parameter window (a parameter of +deglare, +flat)"),
        ("star-brief+flat:n_features=3", "+flat: unknown parameter n_features (a parameter of star-brief)"),
        ("sift:a=1,b=2,c=3,d=4,e=5,f=6,g=7", "sift: unknown parameters a, b, c, d, e and 2 more; known: detector,"),
    ],
)
def test_an_unknown_parameter_names_what_is_known_and_what_was_meant(spec, message):
    """Before, ncc, phase-correlation, the Siamese and fusion methods and every modifier said "__init__() got an
    unexpected keyword argument 'foo'" (or flat_modifier()...), naming neither what they take nor the name meant,
    and the feature presets listed theirs without a suggestion; a modifier's parameter given to the method (or
    the reverse) was not said to be the other's."""
    from tralign.errors import ConfigError
    from tralign.methods import METHODS, make_method

    try:
        METHODS.get(spec.split(":")[0].split("+")[0]).require_packages()
    except ImportError as err:  # refused for that first (snn without torch)
        pytest.skip(f"{spec}: {err}")
    with pytest.raises(ConfigError) as err:
        make_method(spec)
    assert message in str(err.value)


def test_a_parameter_without_a_name_is_a_config_error():
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    # it said "sift: unknown parameter(s) ; known: ..."
    with pytest.raises(ConfigError, match=r"parameter '=3' has no name"):
        make_method("sift:=3")


def test_a_plugins_factory_with_kwargs_takes_any_parameter(monkeypatch):
    """A bare factory that takes **kwargs declares no parameter list: the check must not refuse what it takes."""
    from tralign.methods import METHODS, Preset, make_method
    from tralign.methods.ncc import CentreStripNCC

    def factory(strip_width: float = 0.5, **extra):
        aligner = CentreStripNCC(strip_width=strip_width)
        aligner.extra = extra
        return aligner

    METHODS.load()
    monkeypatch.setitem(METHODS._items, "kwargs-plugin", Preset.of("kwargs-plugin", factory))
    assert make_method("kwargs-plugin:strip_width=0.4,anything=1").extra == {"anything": 1}


def _methods_table() -> list[list[str]]:
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "methods.md").read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    return [[cell.strip() for cell in re.split(r"(?<!\\)\|", row)[1:-1]] for row in rows]


def test_the_methods_page_says_what_the_presets_use():
    """docs/methods.md's table against each preset's defaults: N, the |dy| gate, the vote's range and offsets,
    and which GRIEF presets are upright (it said grief-surf was not, whose preset has upright=True)."""
    rows = _methods_table()
    assert len(rows) >= 5
    for preset_cell, features, n, _selection, _matching, gate, histogram, _estimate in rows:
        names = re.findall(r"`([a-z0-9-]+)`", preset_cell)
        assert names, preset_cell
        for name in names:
            defaults = METHODS.get(name).defaults
            if n == "–":
                assert "n_features" not in defaults, name
                continue
            assert defaults["n_features"] == int(n), name
            assert defaults["max_dy"] == float(re.search(r"< (\d+)", gate).group(1)), name
            bins = re.search(r"(\d+) × (\d+) px", histogram)  # count x width, over +-half their span
            if bins:
                assert defaults["bin_width"] == float(bins.group(2)), name
                assert 2 * defaults["vote_range"] / defaults["bin_width"] == int(bins.group(1)), name
            else:
                assert defaults["bin_width"] == float(re.search(r"(\d+) px bins", histogram).group(1)), name
                assert defaults["vote_range"] == float(re.search(r"±(\d+)", histogram).group(1)), name
            offsets = re.search(r"at (\d+) sub-bin offsets", histogram)
            assert defaults["n_offsets"] == (int(offsets.group(1)) if offsets else 1), name
        if features.startswith("upright except"):
            oriented = set(re.findall(r"`([a-z0-9-]+)`", features.split(";")[0]))
            for name in names:
                assert METHODS.get(name).defaults["upright"] is (name not in oriented), name


@pytest.mark.parametrize("spec", ["snn", "snn-slide+lit", "snn:variant=dense"])
def test_a_method_whose_package_is_missing_is_refused_when_built(monkeypatch, spec):
    """snn and snn-slide import torch at their first image: without torch make_method built them, `tralign doctor`
    said "ok", the contract test failed instead of skipping and every image of an evaluation failed. The preset's
    ``requires`` are now checked first, with an error that is a ConfigError (one line on the command line) and an
    ImportError naming the module (callers skip on it; doctor and list name the fix by it)."""
    import importlib.util

    from tralign.errors import ConfigError
    from tralign.methods import make_method

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "torch" else real(name, *a))
    with pytest.raises(ImportError) as err:
        make_method(spec)
    assert isinstance(err.value, ConfigError) and err.value.name == "torch"
    assert "is unavailable here: No module named 'torch'" in str(err.value)
