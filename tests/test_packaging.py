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


def _pins(path) -> dict[str, str]:
    import re

    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    return pins


def test_the_lock_agrees_with_the_constraints_and_covers_every_dependency():
    import re
    import tomllib
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    lock, constraints = _pins(repo / "requirements.lock"), _pins(repo / "constraints.txt")
    assert constraints == {"torch": "2.13.0", "opencv-contrib-python-headless": "4.14.0.94"}
    for name, version in constraints.items():
        assert lock.get(name) == version, name
    assert not set(lock) & {"opencv-python", "opencv-python-headless", "opencv-contrib-python", "torchvision", "tralign"}
    assert all(re.fullmatch(r"[0-9][0-9A-Za-z.]*", v) for v in lock.values()), "every line of the lock is an exact pin"
    project = tomllib.loads((repo / "pyproject.toml").read_text())["project"]
    wanted = list(project["dependencies"])
    for _extra, requirements in project["optional-dependencies"].items():
        wanted += [r for r in requirements if not r.startswith("tralign[")]
    for requirement in wanted:
        name = re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.\-]+", requirement).group(0)).lower()
        assert name in lock, f"{requirement} (pyproject.toml) is not pinned in requirements.lock: run `make lock`"
