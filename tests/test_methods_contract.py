"""Every registered aligner recovers a known synthetic shift in both directions."""

from __future__ import annotations

import pytest

from conftest import shifted_pair
from tralign.methods import METHODS


def _case(name: str) -> object:
    # methods whose networks take seconds per image on a CPU (ALIKED, DISK) run with -m slow
    return pytest.param(name, marks=pytest.mark.slow) if getattr(METHODS.get(name), "slow", False) else name


@pytest.mark.parametrize("name", [_case(name) for name in METHODS.names()])
def test_every_method_recovers_a_known_shift(name, texture):
    from tralign.methods import make_method

    try:
        aligner = make_method(name)
    except ImportError as err:  # an optional dependency (e.g. a pretrained-weights package)
        pytest.skip(f"{name}: {err}")
    for shift in (-37, 23):
        map_img, live_img = shifted_pair(shift, base=texture)
        estimate = aligner.align(map_img, live_img)
        assert estimate.shift is not None, f"{name}: no estimate ({estimate.reason})"
        # a method whose curve is quantised coarsely may declare a wider sub-pixel tolerance
        tolerance = getattr(METHODS.get(name), "shift_tolerance_px", 2.0)
        assert estimate.shift == pytest.approx(shift, abs=tolerance), f"{name}: {estimate.shift} for {shift}"
