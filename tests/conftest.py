"""Shared fixtures. Real-data tests find the full sets (michigan/ and stromovka/) in, in this order:
``$TRALIGN_DATA`` if set; ``../shared/data`` next to the repository if it exists (CI); else the
folder ``tralign data get`` writes to (``~/.local/share/tralign`` on Linux). They skip, with
the reason shown, when the sets are not there."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from tralign.datasets.public import data_root, missing_sets

REPO = Path(__file__).resolve().parents[1]
DATA_ROOT = data_root(shared=REPO.parent / "shared" / "data")

cv2.setNumThreads(1)

# Caches the code keeps in the user's folder (exported ONNX models, heat maps) go to one folder of this
# checkout instead, shared by the workers and by the CLI subprocesses the tests start: a test run leaves
# nothing in ~/.cache, and a second run reuses the exports. A TRALIGN_CACHE set by the caller wins.
os.environ.setdefault("TRALIGN_CACHE", str(REPO / ".cache" / "tests"))

if os.environ.get("PYTEST_XDIST_WORKER"):
    # a pytest-xdist worker starts with COLUMNS=80 and LINES=24 set, which would fix the CLI's console
    # at 80 columns for good (created at import); a serial run has neither: let both behave alike
    for name in ("COLUMNS", "LINES"):
        os.environ.pop(name, None)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # `-m "not realdata"` then runs exactly the tests that work without the full data sets.
    for item in items:
        if "data_root" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.realdata)


@pytest.fixture(scope="session")
def data_root() -> Path:
    # a folder left by an unfinished `tralign data get` is as good as none: the tests would fail on it, not skip
    problems = missing_sets(DATA_ROOT)
    if problems:
        pytest.skip(
            f"full data sets not usable: {'; '.join(problems)} (`tralign data get michigan stromovka`, or set TRALIGN_DATA)"
        )
    return DATA_ROOT


def textured_image(width: int = 1400, height: int = 384, seed: int = 0) -> np.ndarray:
    """Multi-scale smooth noise: rich in corners and blobs at every scale, no repetition."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width), np.float32)
    for step in (2, 5, 11, 25):
        coarse = rng.random((height // step + 1, width // step + 1)).astype(np.float32)
        img += cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def twelve_bit(img: np.ndarray, seed: int = 0) -> np.ndarray:
    """``img`` (uint8) as a 12-bit camera's uint16 frame: values 0..4095 in the low bits, ``>> 4``
    gives ``img`` back (random low bits, so a conversion that rounds or scales shows)."""
    low = np.random.default_rng(seed).integers(0, 16, img.shape, dtype=np.uint16)
    return (img.astype(np.uint16) << 4) | low


def shifted_pair(shift: int, width: int = 1024, base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Map and live crops of one texture such that x_live - x_map == shift."""
    base = textured_image() if base is None else base
    x0 = (base.shape[1] - width) // 2
    return base[:, x0 : x0 + width].copy(), base[:, x0 - shift : x0 - shift + width].copy()


@pytest.fixture(scope="session")
def texture() -> np.ndarray:
    return textured_image()
