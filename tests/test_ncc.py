"""``ncc``: the map's centre strip slid over the live image."""

from __future__ import annotations

import pytest

from conftest import shifted_pair, textured_image
from tralign.errors import ConfigError
from tralign.methods import make_method


@pytest.fixture(scope="module")
def wide():
    return textured_image(width=1800)


@pytest.mark.parametrize("shift", [-250, -40, 0, 75, 250])
def test_shifts_inside_the_range_are_found_with_the_right_sign(wide, shift):
    est = make_method("ncc").align(*shifted_pair(shift, base=wide))
    assert est.shift is not None and abs(est.shift - shift) < 1.0, (shift, est.shift)


@pytest.mark.parametrize("shift", [-270, -258, 258, 270])
def test_a_shift_past_the_range_answers_its_end_and_says_so(wide, shift):
    # strip_width 0.5 of 1024 px searches -256..+256: past that the best column is the end one
    est = make_method("ncc").align(*shifted_pair(shift, base=wide))
    assert est.shift == (256.0 if shift > 0 else -256.0) and est.info["at_range_end"]
    inside = make_method("ncc").align(*shifted_pair(250 if shift > 0 else -250, base=wide))
    assert not inside.info["at_range_end"]


def test_bad_strip_settings_are_config_errors():
    with pytest.raises(ConfigError):
        make_method("ncc:strip_width=1.5")
