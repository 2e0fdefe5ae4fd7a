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


def _tiny_checkout(root, files):
    """A checkout with the real pyproject.toml and MANIFEST.in around ``files`` (paths below it)."""
    import shutil
    import tomllib
    from pathlib import Path

    from packaging.requirements import Requirement

    repo = Path(__file__).resolve().parents[1]
    backend = Requirement(tomllib.loads((repo / "pyproject.toml").read_text())["build-system"]["requires"][0])
    try:
        have = md.version(backend.name)
    except md.PackageNotFoundError:
        pytest.skip(f"{backend.name} is not installed: nothing to build with")
    if not backend.specifier.contains(have):  # a venv's own setuptools may predate the one the build asks for
        pytest.skip(f"{backend.name} {have} here; the build needs {backend}")
    for name in ("pyproject.toml", "MANIFEST.in", "README.md", "LICENSE"):
        shutil.copy(repo / name, root / name)
    for name in ["src/tralign/__init__.py", *files]:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text("x")


def _build(root, kind):
    """The names in the ``kind`` ("wheel" or "sdist") that setuptools builds of ``root``."""
    import subprocess
    import sys
    import tarfile
    import zipfile

    build = f"import sys; from setuptools import build_meta; print(build_meta.build_{kind}(sys.argv[1]))"
    made = subprocess.run(
        [sys.executable, "-c", build, str(root / "dist")], cwd=root, capture_output=True, text=True, check=True
    ).stdout.split()[-1]
    if kind == "wheel":
        return set(zipfile.ZipFile(root / "dist" / made).namelist())
    with tarfile.open(root / "dist" / made) as archive:
        return {name.partition("/")[2] for name in archive.getnames()}


def test_the_wheel_leaves_out_the_resume_state_that_training_leaves_in_a_model_folder(tmp_path):
    """docs/grief.md evolves into src/tralign/models/grief-*, docs/learned-features.md trains into
    src/tralign/models/snn-*: their state.json and checkpoint.pt (optimizer state) went into every
    wheel built from that checkout."""
    shipped = ["models/grief-x/comparisons.txt", "models/snn-x/weights.pt", "models/snn-x/config.json"]
    state = ["models/grief-x/state.json", "models/grief-x/state.json.tmp", "models/snn-x/checkpoint.pt"]
    _tiny_checkout(tmp_path, [f"src/tralign/{name}" for name in [*shipped, *state, "models/snn-x/.checkpoint.pt.tmp"]])
    names = _build(tmp_path, "wheel")
    assert {f"tralign/{name}" for name in shipped} <= names
    assert not {n for n in names if "state.json" in n or "checkpoint.pt" in n}, sorted(names)


def test_the_sdist_ships_no_half_of_the_test_suite(tmp_path):
    """setuptools' default took tests/test_*.py into the sdist (95 of 128 files) without conftest.py,
    the helpers, faults/ or fuzz/: pytest in the unpacked sdist failed on fixtures it did not have."""
    _tiny_checkout(tmp_path, ["tests/test_x.py", "tests/conftest.py", "tests/helpers.py"])
    names = _build(tmp_path, "sdist")
    assert "src/tralign/__init__.py" in names and "pyproject.toml" in names
    assert not {n for n in names if n.startswith("tests")}, sorted(names)
