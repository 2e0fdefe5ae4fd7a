"""+mimic: the map image given the live image's tone curve (histogram specification) before a pair is compared."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import shifted_pair
from tralign.errors import ConfigError
from tralign.images.conditions import glare
from tralign.methods import make_method
from tralign.methods.glare import glare_floor
from tralign.methods.mimic import MimicAligner, clipped_share, histograms, retone, tone_table


def overexposed(img: np.ndarray, gain: float = 3.0) -> np.ndarray:
    """A global monotonic tone change with clipping: linear light times ``gain``, re-encoded, clipped at white."""
    lin = (img.astype(np.float64) / 255.0) ** 2.2
    return np.clip(np.rint(255.0 * np.clip(gain * lin, 0.0, 1.0) ** (1 / 2.2)), 0, 255).astype(np.uint8)


def test_a_global_monotonic_tone_change_is_reproduced_exactly(texture):
    """If live = f(map) for a monotonic f, histogram specification of the map onto the live image gives f(map), pixel
    for pixel: every map level goes to the live level at its mid-rank, which is f of it (ties included)."""
    map_img = texture[:, :1024]
    for f in (overexposed, lambda im: 255 - (255 - im) // 3, lambda im: (im // 2) + 100):
        live = f(map_img)
        assert np.array_equal(retone(map_img, histograms(live)), live)


def test_clipping_is_reproduced_on_the_same_scene_pixels(texture):
    map_img = texture[:, :1024]
    live = overexposed(map_img, gain=6.0)
    out = retone(map_img, histograms(live))
    assert clipped_share(live, 255) > 0.2
    assert np.array_equal(out == 255, live == 255)


def test_the_tone_table_is_monotonic_and_the_identity_on_its_own_histogram(texture):
    hist = histograms(texture)[0]
    table = tone_table(hist, hist)
    present = hist > 0
    assert np.array_equal(table[present], np.arange(256)[present])
    other = histograms(overexposed(texture))[0]
    assert np.all(np.diff(tone_table(hist, other).astype(int)) >= 0)


def test_colour_is_matched_channel_by_channel(texture):
    """Each channel gets its own tone curve: three different monotonic changes are each reproduced exactly."""
    bgr = np.dstack([texture, 255 - texture, texture // 2])
    target = np.dstack([overexposed(bgr[..., 0]), bgr[..., 1] // 4, overexposed(bgr[..., 2], gain=8.0)])
    assert np.array_equal(retone(bgr, histograms(target)), target)
    grey_target = histograms(overexposed(texture))
    assert np.array_equal(retone(bgr, grey_target)[..., 0], overexposed(texture))


def test_a_shut_gate_is_the_wrapped_aligner_bit_for_bit(texture):
    map_img, live_img = shifted_pair(23, base=texture)
    assert clipped_share(live_img) < 0.01
    plain = make_method("star-brief").align(map_img, live_img)
    gated = make_method("star-brief+mimic").align(map_img, live_img)
    assert gated.shift == plain.shift and gated.confidence == plain.confidence and gated.n_matches == plain.n_matches
    assert gated.info["mimic"]["retoned"] is False


@pytest.mark.parametrize("shift", [-41, 29])
def test_under_glare_the_shift_keeps_its_sign_and_the_map_is_retoned(texture, shift):
    """The robustness grid's glare at 0.9 on the live crop: x_live - x_map recovered, the gate open, deterministic."""
    map_img, live_img = shifted_pair(shift, base=texture)
    glared = glare(live_img, np.random.default_rng(0), severity=0.9)
    assert clipped_share(glared) >= 0.01
    aligner = make_method("star-brief+mimic")
    first, again = aligner.align(map_img, glared), aligner.align(map_img, glared)
    assert first.info["mimic"]["retoned"] is True
    assert first.shift == pytest.approx(shift, abs=2.0)
    assert first.shift == again.shift and first.confidence == again.confidence


def test_a_clipped_image_without_a_veil_shuts_the_default_gate(texture):
    """Clipped highlights with black left (a clean winter image's snow and sky) are not glare: the default gate keeps
    the pair as given; floor=0 leaves the clipped test alone and opens it."""
    map_img, live_img = shifted_pair(23, base=texture)
    live = np.clip((live_img.astype(np.int32) - 100) * 3, 0, 255).astype(np.uint8)  # black shadows, white highlights
    assert clipped_share(live) >= 0.01 and glare_floor(live) < 0.005
    assert make_method("star-brief+mimic").align(map_img, live).info["mimic"]["retoned"] is False
    assert make_method("star-brief+mimic:floor=0").align(map_img, live).info["mimic"]["retoned"] is True


def test_bad_parameters_and_images_are_refused():
    inner = make_method("star-brief")
    with pytest.raises(ConfigError):
        MimicAligner(inner, clipped=1.5)
    with pytest.raises(ConfigError):
        MimicAligner(inner, sat=0)
    with pytest.raises(ConfigError):
        MimicAligner(inner, floor=-0.1)
    with pytest.raises(ConfigError):
        histograms(np.zeros((4, 4), np.float32))
    with pytest.raises(ConfigError):
        retone(np.zeros((4, 4, 3), np.uint8), np.ones((2, 256), np.int64))


# --- inside fuse: fuse:mimic=0|1|1 (the default fuse's), one XFeat pass for the re-toned map ---------------------------


@pytest.fixture(scope="module")
def glared_pair(texture):
    """A colour pair, as fuse loads it: x_live - x_map = -41, the live crop under the grid's glare at 0.9."""
    map_img, live_img = shifted_pair(-41, base=texture)
    live_img = glare(live_img, np.random.default_rng(0), severity=0.9)
    return np.dstack([map_img] * 3), np.dstack([live_img] * 3)


def test_fuse_mimics_the_members_it_names_exactly_as_the_modifier_does(glared_pair):
    """Without the shared XFeat pass, fuse:mimic=0|1|1 and members wrapped in +mimic are the same computation: same
    answer, bit for bit, and the gate is open on the glared pair."""
    map_img, live_img = glared_pair
    members = "grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat"
    flagged = make_method(f"fuse:members={members},mimic=0|1|1,share_xfeat=false").align(map_img, live_img)
    wrapped = "grief-star-brief|grief-xfeat:scale=0.5&mimic|snn-xfeat&mimic"
    modified = make_method(f"fuse:members={wrapped},share_xfeat=false").align(map_img, live_img)
    plain = make_method(f"fuse:members={members},share_xfeat=false").align(map_img, live_img)
    assert flagged.shift == modified.shift and flagged.confidence == modified.confidence
    answers = [list(e.info["members"].values()) for e in (flagged, modified, plain)]
    assert answers[0] == answers[1] != answers[2]
    assert flagged.shift == pytest.approx(-41, abs=2.0)


def test_the_default_fuse_mimics_and_is_plain_fuse_where_the_gate_shuts(glared_pair, texture):
    import pickle

    fuse = make_method("fuse")
    assert fuse.mimic == (1, 2) and fuse.config()["mimic"] == [1, 2]
    assert "mimic" not in make_method("fuse:mimic=none").config()
    map_img, live_img = glared_pair
    glared = fuse.align(map_img, live_img)
    assert glared.shift == pytest.approx(-41, abs=2.0) and glared.info["mimic"] is True
    assert fuse.compare_live(fuse.prepare(map_img), live_img).shift == glared.shift  # the robot's path
    prepared = fuse.prepare(map_img)
    again = pickle.loads(pickle.dumps(prepared))  # the disk cache's round trip
    assert np.array_equal(again.image, prepared.image) and len(again) == len(prepared)
    assert fuse.compare(again, fuse.prepare(live_img)).shift == glared.shift
    clean_map, clean_live = (np.dstack([im] * 3) for im in shifted_pair(23, base=texture))
    off = make_method("fuse:mimic=none")
    day = fuse.align(clean_map, clean_live)
    assert day.info["mimic"] is False and "mimic" not in off.align(clean_map, clean_live).info
    assert day.info["members"] == off.align(clean_map, clean_live).info["members"]


def test_fuse_refuses_a_malformed_mimic():
    for bad in ("1|1", "0|2|1", "yes"):
        with pytest.raises(ConfigError):
            make_method(f"fuse:mimic={bad}")
