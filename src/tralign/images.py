"""Image loading with errors that name the file."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from tralign.errors import DataError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff")


def load_image(path: str | Path, color: bool = False) -> np.ndarray:
    """Read an image as uint8 grayscale (H, W) or BGR colour (H, W, 3)."""
    path = Path(path)
    if not path.is_file():
        raise DataError("image file not found", path=path)
    if path.suffix.lower() in FILESTORAGE_EXTENSIONS:
        return _load_filestorage_image(path, color)
    data = np.fromfile(str(path), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DataError("cannot decode image (corrupt or unsupported format)", path=path)
    return img


FILESTORAGE_EXTENSIONS = (".yaml", ".yml", ".xml")


def _load_filestorage_image(path: Path, color: bool, node: str = "Image") -> np.ndarray:
    """The ``Image`` matrix of an OpenCV FileStorage file (e.g. a stroll_bearnav map)."""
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
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def find_image(stem_path: Path) -> Path | None:
    """The file ``stem_path`` with any supported image extension, or None."""
    for ext in IMAGE_EXTENSIONS:
        for candidate in (stem_path.with_suffix(ext), stem_path.with_suffix(ext.upper())):
            if candidate.is_file():
                return candidate
    return None
