"""Known-shift pairs: map and live crops of one image at known horizontal offsets.

From any images, ``known_shift_pairs`` cuts a map crop and a live crop of the same size
whose left edges differ, so the ground truth is exact: a scene point at source column ``X``
is at ``X - x_map0`` in the map crop and ``X - x_live0`` in the live crop, hence

    gt = x_live - x_map = x_map0 - x_live0     (positive: the scene moved right in the live crop)

The live crop can be rendered under a synthetic condition (``tralign.datasets.conditions``)
to make pairs that are both hard and exactly labelled, for tests and for training networks.
Everything random (offsets, crop positions, condition noise) follows ``seed``.

As a loader (``--loader known-shift``, never auto-detected) it takes a folder of images, or a
single image, and makes ``pairs_per_image`` pairs from each.
"""

from __future__ import annotations

import numbers
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, overload

from tralign.datasets import LOADERS
from tralign.datasets.base import Dataset
from tralign.errors import ConfigError, DataError
from tralign.images import IMAGE_EXTENSIONS
from tralign.types import ImageRef, Pair

if TYPE_CHECKING:
    import numpy as np


def _image_size(path: Path) -> tuple[int, int]:
    import cv2  # on use: discovering the loaders (the CLI's --loader choices) imports no OpenCV

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DataError("cannot read image (missing, corrupt or unsupported)", path=path)
    return img.shape[1], img.shape[0]


class KnownShiftPairs(Sequence[Pair]):
    """The pairs of :func:`known_shift_pairs`, made when asked for from one row of integers each.

    A list of 100,000 ``Pair`` objects holds tens of MB (docs/speed.md); these rows hold 24 bytes a pair, so the
    memory of a run over known-shift pairs does not grow with their number (the runner and
    its graph take pairs by index, a block at a time). Equal pairs come back on every access.
    """

    def __init__(self, paths: list[Path], table: np.ndarray, sizes: np.ndarray, max_dy: int):
        self._paths, self._table, self._sizes, self._max_dy = paths, table, sizes, max_dy

    def __len__(self) -> int:
        return len(self._table)

    @overload
    def __getitem__(self, index: int) -> Pair: ...

    @overload
    def __getitem__(self, index: slice) -> list[Pair]: ...

    def __getitem__(self, index: int | slice) -> Pair | list[Pair]:
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        image_index, k, shift, x_map0, x_live0, dy = (int(v) for v in self._table[index])
        path = self._paths[image_index]
        w, h = (int(v) for v in self._sizes[image_index])
        return Pair(
            id=f"{image_index:04d}-{path.stem}/{k:03d}{shift:+d}px",
            map_image=ImageRef(path, crop=(x_map0, self._max_dy, w, h)),
            live_image=ImageRef(path, crop=(x_live0, self._max_dy + dy, w, h)),
            gt_shift=float(shift),
            condition="clean",
            sequence=f"img{image_index:04d}",
            position=image_index,
            tags=("synthetic-shift",),
        )

    def __iter__(self) -> Iterator[Pair]:
        return (self[i] for i in range(len(self)))


def known_shift_pairs(
    images: Iterable[str | Path],
    crop_width: int | float = 0.7,
    max_shift: int = 100,
    shifts: Sequence[int] | None = None,
    pairs_per_image: int = 4,
    max_dy: int = 0,
    condition: str | None = None,
    severity: float | None = None,
    seed: int = 0,
    name: str = "known-shift",
) -> Dataset:
    """A Dataset of crop pairs with exact ground truth ``gt = x_live - x_map`` (integer px).

    ``crop_width``: crop width in px, or a fraction of each image's width. ``shifts``: the
    offsets to use, cycled over each image's pairs; otherwise offsets are drawn uniformly from
    ``[-max_shift, max_shift]``. ``max_dy``: the live crop may also sit up to this many rows
    lower or higher (crops then lose ``max_dy`` rows; the ground truth stays horizontal).
    An image too narrow for a shift is reported in ``problems`` and skipped.
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    paths = [Path(p) for p in images]
    if not paths:
        raise ConfigError("known_shift_pairs needs at least one image")
    # numpy's own refusals of these ("negative dimensions", "low >= high") named no argument
    for arg, value in (("pairs_per_image", pairs_per_image), ("max_shift", max_shift), ("max_dy", max_dy)):
        if not isinstance(value, numbers.Integral) or value < 0:
            raise ConfigError(f"known_shift_pairs: {arg} must be an integer >= 0, not {value!r}")
    # int() made a shift of 3.7 px a pair labelled 3: the ground truth is whole pixels only
    if shifts and any(not float(v).is_integer() for v in shifts):
        raise ConfigError(f"known_shift_pairs: shifts must be whole pixels, not {list(shifts)}")
    problems: list[DataError] = []
    # One row per pair: image, k, shift, x_map0, x_live0, dy (see KnownShiftPairs).
    table = np.empty((len(paths) * pairs_per_image, 6), dtype=np.int32)
    sizes = np.zeros((len(paths), 2), dtype=np.int32)  # crop width and height per image
    n = 0
    for image_index, path in enumerate(paths):
        try:
            width, height = _image_size(path)
        except DataError as err:
            problems.append(err)
            continue
        # Integral, not "not float": a numpy float (np.float32(0.7)) was int()-ed to a 0 px crop
        w = int(crop_width) if isinstance(crop_width, numbers.Integral) else int(round(float(crop_width) * width))
        h = height - 2 * max_dy
        if w <= 0 or h <= 0 or w > width:
            problems.append(DataError(f"crop {w}x{h} does not fit an image of {width}x{height}", path=path))
            continue
        sizes[image_index] = w, h
        for k in range(pairs_per_image):
            shift = int(shifts[k % len(shifts)]) if shifts else int(rng.integers(-max_shift, max_shift + 1))
            # Both crops must fit: x_map0 in [0, width - w] and x_live0 = x_map0 - shift too.
            lo, hi = max(0, shift), min(width - w, width - w + shift)
            if lo > hi:
                problems.append(DataError(f"shift {shift} px does not fit a {w} px crop of a {width} px image", path=path))
                continue
            x_map0 = int(rng.integers(lo, hi + 1))
            dy = int(rng.integers(-max_dy, max_dy + 1)) if max_dy else 0
            table[n] = image_index, k, shift, x_map0, x_map0 - shift, dy
            n += 1
    pairs = KnownShiftPairs(paths, table[:n].copy(), sizes, max_dy)
    root = paths[0].parent if len(paths) == 1 else Path(*_common_parts(paths))
    dataset = Dataset(
        name=name,
        root=root,
        pairs=pairs,
        loader="known-shift",
        options={"crop_width": crop_width, "max_shift": max_shift, "pairs_per_image": pairs_per_image, "seed": seed},
        problems=problems,
    )
    if condition is not None and condition not in ("clean", "none"):
        from tralign.datasets.conditions import with_condition

        dataset = with_condition(dataset, condition, severity=severity, seed=seed)
    return dataset


def _common_parts(paths: list[Path]) -> tuple[str, ...]:
    parts = [p.resolve().parent.parts for p in paths]
    common: list[str] = []
    for level in zip(*parts, strict=False):
        if len(set(level)) != 1:
            break
        common.append(level[0])
    return tuple(common) or ("/",)


def detect(path: Path) -> bool:
    """Never detected: any folder of images would match. Name it with ``--loader known-shift``."""
    return False


def load(
    path: Path,
    pairs_per_image: int = 4,
    max_shift: int = 100,
    seed: int = 0,
    name: str | None = None,
) -> Dataset:
    path = Path(path)
    if path.is_file():
        images = [path]
    else:
        images = sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not images:
        raise DataError("no images found", path=path)
    return known_shift_pairs(
        images, max_shift=max_shift, pairs_per_image=pairs_per_image, seed=seed, name=name or f"{path.stem}-known-shift"
    )


LOADERS.register("known-shift", (detect, load), doc="crops of any images at known horizontal offsets (never auto-detected)")
