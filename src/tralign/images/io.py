"""Image files: loading with errors that name the file, and OpenCV FileStorage images."""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tralign.errors import DataError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff")


def load_image(path: str | Path, color: bool = False) -> np.ndarray:
    """Read an image as uint8 grayscale (H, W) or BGR colour (H, W, 3)."""
    import cv2  # on use, here and below: data-set discovery and `tralign list` stay free of OpenCV

    path = Path(path)
    if not path.is_file():
        raise DataError("image file not found", path=path)
    if path.suffix.lower() in FILESTORAGE_EXTENSIONS:
        return _load_filestorage_image(path, color)
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as err:  # permissions, I/O errors: the input's fault, not the method's
        raise DataError(f"cannot read image: {err.strerror or err}", path=path) from None
    if data.size == 0:
        raise DataError("empty image file (0 bytes)", path=path)
    try:
        img = cv2.imdecode(data, cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise DataError("cannot decode image (corrupt or unsupported format)", path=path)
    return img


def load_view(
    path: str | Path,
    color: bool = False,
    crop: tuple[int, int, int, int] | None = None,
    transforms: Sequence[tuple[str, Sequence[tuple[str, Any]]]] = (),
    seed: int = 0,
) -> np.ndarray:
    """The image at ``path`` as a pair sees it: cropped to ``crop`` (``x, y, width, height`` in
    source pixels), then passed through ``transforms`` (``(name, params)`` entries of
    ``tralign.images.conditions.TRANSFORMS``) in order, all drawing from one generator seeded
    with ``seed``. This is ``tralign.types.ImageRef.load``."""
    img = load_image(path, color=color)
    if crop is not None:
        x, y, w, h = crop
        if x < 0 or y < 0 or x + w > img.shape[1] or y + h > img.shape[0]:
            raise DataError(f"crop {crop} outside image of size {img.shape[1]}x{img.shape[0]}", path=Path(path))
        img = img[y : y + h, x : x + w].copy()
    if transforms:
        from tralign.images.conditions import TRANSFORMS

        rng = np.random.default_rng(seed)
        for name, params in transforms:
            img = TRANSFORMS.get(name)(img, rng=rng, **dict(params))
    return img


def freeze_arrays(value: Any) -> Any:
    """Make every numpy array in ``value`` (nested in tuples, lists, dicts, dataclasses)
    read-only and return ``value``: cached images are shared between pairs, so a method
    that wrote into one would change the answers of later pairs.

    This stops numpy writes only: OpenCV's Python binding ignores the flag on its input
    arrays, so a cv2 call that works in place (``phaseCorrelate`` with a window) must be
    avoided in the method itself; the every-method determinism test catches both.
    """
    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    elif isinstance(value, (tuple, list)):
        for item in value:
            freeze_arrays(item)
    elif isinstance(value, dict):
        for item in value.values():
            freeze_arrays(item)
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            freeze_arrays(getattr(value, f.name))
    return value


FILESTORAGE_EXTENSIONS = (".yaml", ".yml", ".xml")
#: OpenCV's FileStorage parsers recurse once per nesting level and overflow the C stack
#: (a segfault that kills the whole run) somewhere above a few thousand levels; files
#: written by OpenCV nest a handful of levels, so anything deeper is refused unparsed.
MAX_FILESTORAGE_NESTING = 200
MAX_FILESTORAGE_BYTES = 1 << 30
_BLOCK_PREFIX = re.compile(rb"^[ \t\-?:]*", re.MULTILINE)


def check_filestorage(path: Path) -> None:
    """Raise DataError when ``path`` is too large or nests too deeply to hand to OpenCV.

    The depth is over-estimated (brackets inside quoted strings count too), which can only
    refuse a strange file, never let a dangerous one through.
    """
    try:
        size = path.stat().st_size
        if size > MAX_FILESTORAGE_BYTES:
            raise DataError(f"OpenCV FileStorage file of {size} bytes is over the {MAX_FILESTORAGE_BYTES}-byte limit", path=path)
        data = path.read_bytes()
    except OSError as err:
        raise DataError(f"cannot read file: {err.strerror or err}", path=path) from None
    raw = np.frombuffer(data, np.uint8)
    if path.suffix.lower() == ".xml":
        opens = (raw[:-1] == ord("<")) & ((raw[1:] != ord("/")) & (raw[1:] != ord("?")) & (raw[1:] != ord("!")))
        closes = ((raw[:-1] == ord("<")) & (raw[1:] == ord("/"))) | ((raw[:-1] == ord("/")) & (raw[1:] == ord(">")))
        depth = int(np.cumsum(opens.astype(np.int64) - closes).max(initial=0))
    else:
        flow = (raw == ord("[")).astype(np.int64) + (raw == ord("{")) - (raw == ord("]")) - (raw == ord("}"))
        # block nesting (indentation, compact "- - -") is bounded by the prefix of the line
        block = max((len(m.group()) for m in _BLOCK_PREFIX.finditer(data)), default=0)
        depth = max(int(np.cumsum(flow).max(initial=0)), block)
    if depth > MAX_FILESTORAGE_NESTING:
        raise DataError(
            f"OpenCV FileStorage file nests {depth} levels deep (limit {MAX_FILESTORAGE_NESTING}): refused unparsed", path=path
        )


def _load_filestorage_image(path: Path, color: bool, node: str = "Image") -> np.ndarray:
    """The ``Image`` matrix of an OpenCV FileStorage file (e.g. a stroll_bearnav map)."""
    import cv2

    check_filestorage(path)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # the parser's error surfaces as either
        cause = err.__cause__ or err
        raise DataError(f"cannot parse OpenCV FileStorage file: {str(cause).splitlines()[-1]}", path=path) from None
    try:
        if not fs.isOpened():
            raise DataError("cannot open OpenCV FileStorage file", path=path)
        img = fs.getNode(node).mat()
    finally:
        fs.release()
    if img is None or img.size == 0:
        raise DataError(f"no {node!r} matrix in this file", path=path)
    if img.dtype != np.uint8 or img.ndim not in (2, 3):
        raise DataError(f"{node!r} is {img.dtype} with shape {img.shape}, not an 8-bit image", path=path)
    if color and img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if not color and img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def to_gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        import cv2

        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def find_image(stem_path: Path) -> Path | None:
    """The file ``stem_path`` with any supported image extension, or None."""
    for ext in IMAGE_EXTENSIONS:
        for candidate in (stem_path.with_suffix(ext), stem_path.with_suffix(ext.upper())):
            if candidate.is_file():
                return candidate
    return None
