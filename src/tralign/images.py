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
    data = np.fromfile(str(path), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise DataError("cannot decode image (corrupt or unsupported format)", path=path)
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
