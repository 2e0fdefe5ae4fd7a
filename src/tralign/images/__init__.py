"""Pixels: reading image files (``io``) and rendering synthetic conditions (``conditions``).

This package knows files and arrays only, not pairs or data sets, so every layer above it
(``tralign.types``, data sets, methods) may use it.
"""

from tralign.images.io import (
    IMAGE_EXTENSIONS,
    as_channels,
    check_filestorage,
    check_header_pixels,
    check_min_size,
    check_same_size,
    find_image,
    freeze_arrays,
    load_image,
    load_view,
    to_gray,
)

__all__ = [
    "IMAGE_EXTENSIONS",
    "as_channels",
    "check_filestorage",
    "check_header_pixels",
    "check_min_size",
    "check_same_size",
    "find_image",
    "freeze_arrays",
    "load_image",
    "load_view",
    "to_gray",
]
