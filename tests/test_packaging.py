"""Install hygiene: one OpenCV wheel, pinned torch, the public API."""

from __future__ import annotations

import importlib.metadata as md

import numpy as np
import pytest


def test_no_conflicting_opencv_wheel_is_installed():
    names = {d.metadata["Name"].lower() for d in md.distributions()}
    assert "opencv-contrib-python-headless" in names
    assert not names & {"opencv-python", "opencv-python-headless", "opencv-contrib-python"}


def test_torch_is_the_pinned_cpu_build():
    try:
        version = md.version("torch")
    except md.PackageNotFoundError:
        pytest.skip("torch not installed (install the [nn] extra)")
    assert version.startswith("2.13.0")
    assert "torchvision" not in {d.metadata["Name"].lower() for d in md.distributions()}


def test_one_call_api(texture):
    import tralign
    from conftest import shifted_pair

    map_img, live_img = shifted_pair(30, base=texture)
    estimate = tralign.align(map_img, live_img, method="star-brief")
    assert isinstance(estimate, tralign.Estimate) and estimate.shift == pytest.approx(30, abs=1)
    assert tralign.align(np.zeros_like(map_img), np.zeros_like(live_img), method="star-brief").shift is None
