"""Training pairs for the Siamese aligner (thesis §3.3.2) and exact-ground-truth pairs.

Thesis labelling: the map's centre window against a live window at offset ``o`` is
positive when ``|gt - o| < threshold``. Training computes every offset of one image pair
at once (``SiameseModel.forward`` gives the logits at all shifts), which is the same set of
(window, window, label) pairs the thesis generates, just evaluated in one pass.

Exact-ground-truth pairs need no annotation: one image is translated by a known shift
(``x_live = x_map + shift``, border reflected) and both copies get independent appearance
changes (brightness, contrast, gamma, noise, blur), so training works from few annotated pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from tralign.errors import DataError
from tralign.images import load_image


@dataclass(frozen=True)
class TrainPair:
    map_path: Path
    live_path: Path
    gt_shift: float  # x_live - x_map, image px
    source: str = ""


def pairs_from_datasets(
    paths: list[Path], protocol: str | None = "all-pairs", both_directions: bool = True, problems: list[str] | None = None
) -> list[TrainPair]:
    """Annotated pairs of the named data sets (any tralign loader); with
    ``both_directions`` each pair is also used swapped (live as map, ``-gt``). What the loaders
    reported and left out (a malformed ground-truth line, a missing image: path and line) is
    appended to ``problems``: a training must say which pairs it did not get."""
    from tralign.datasets import open_dataset

    out: list[TrainPair] = []
    for path in paths:
        ds = open_dataset(path, protocol=protocol)
        if problems is not None:
            problems += [str(problem) for problem in ds.problems]
        for pair in ds:
            if pair.gt_shift is None or pair.map_image.crop or pair.map_image.transforms or pair.live_image.transforms:
                continue
            out.append(TrainPair(pair.map_image.path, pair.live_image.path, float(pair.gt_shift), ds.name))
            if both_directions:
                out.append(TrainPair(pair.live_image.path, pair.map_image.path, -float(pair.gt_shift), ds.name))
    if not out:
        raise DataError("no annotated pairs to train on", path=paths[0] if paths else None)
    return out


class ImageBank:
    """Every training image once, grayscale and resized to the network's input height."""

    def __init__(self, height: int, stride: int):
        self.height = height
        self.stride = stride
        self.images: dict[Path, np.ndarray] = {}
        self.scale: dict[Path, float] = {}

    def get(self, path: Path) -> tuple[np.ndarray, float]:
        if path not in self.images:
            gray = load_image(path)
            self.images[path] = self.resize(gray)
            self.scale[path] = self.images[path].shape[1] / gray.shape[1]
        return self.images[path], self.scale[path]

    def resize(self, gray: np.ndarray) -> np.ndarray:
        """A full-size grey image at the network's input height (width a multiple of the stride)."""
        h, w = gray.shape
        new_w = int(round(w * self.height / h / self.stride)) * self.stride
        return cv2.resize(gray, (new_w, self.height), interpolation=cv2.INTER_AREA)


def perturb(img: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """Random appearance change of a uint8 image: brightness, contrast, gamma, blur, noise."""
    x = img.astype(np.float32) / 255.0
    gamma = float(np.exp(rng.normal(0.0, 0.35 * strength)))
    x = np.clip(x, 0, 1) ** gamma
    x = (x - 0.5) * float(np.exp(rng.normal(0.0, 0.25 * strength))) + 0.5 + float(rng.normal(0.0, 0.12 * strength))
    if rng.random() < 0.5 * strength:
        x = cv2.GaussianBlur(x, (0, 0), float(rng.uniform(0.4, 1.5)))
    x = x + rng.normal(0.0, float(rng.uniform(0.0, 0.05 * strength)), x.shape).astype(np.float32)
    return (np.clip(x, 0, 1) * 255).astype(np.uint8)


def translate(img: np.ndarray, shift: float) -> np.ndarray:
    """The image moved right by ``shift`` px (so ``x_out = x_in + shift``), border reflected."""
    m = np.array([[1, 0, shift], [0, 1, 0]], dtype=np.float32)
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)


def synthetic_pair(
    img: np.ndarray, shift: float, rng: np.random.Generator, strength: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """``(map, live)`` from one image with ``x_live - x_map == shift`` (in ``img`` px)."""
    return perturb(img, rng, strength), perturb(translate(img, shift), rng, strength)


def labels(shifts: np.ndarray, gt: float, threshold: float) -> np.ndarray:
    """Thesis labels: 1 where ``|gt - shift| < threshold``."""
    return (np.abs(gt - np.asarray(shifts, dtype=np.float64)) < threshold).astype(np.float32)
