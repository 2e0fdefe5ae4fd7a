"""A small on-disk cache for per-image results that are slow to compute (Selective Search
boxes), keyed by the image's pixel content, the configuration that produced them and the
version of the code (:func:`tralign.evaluation.cache.code_version`).

The folder is ``$TRALIGN_CACHE`` when set, else ``~/.cache/tralign``. Entries are the disk
cache's own (:class:`tralign.evaluation.cache.DiskCache`): a ``.npy`` payload (never a
pickle) behind a SHA-256 of it, written atomically. A damaged, truncated or empty entry, or
one whose array fails the reader's check (``valid``: e.g. NaN boxes), is removed, recomputed
and rewritten, never trusted.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tralign.evaluation.cache import DiskCache


def cache_root() -> Path:
    env = os.environ.get("TRALIGN_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "tralign"


class ArrayCache:
    """``get_or_compute(img, compute)``: an array per (namespace, config, image content).

    ``valid(array)``: whether a stored array may be used (say, finite and of the right shape).
    """

    def __init__(
        self,
        namespace: str,
        config: dict[str, Any],
        root: Path | None = None,
        valid: Callable[[np.ndarray], bool] | None = None,
    ):
        self.config = config
        self.disk = DiskCache((root or cache_root()) / namespace)
        self.valid = valid
        self.hits = 0
        self.misses = 0

    @property
    def folder(self) -> Path:
        return self.disk.root

    def path(self, img: np.ndarray) -> Path:
        return self.disk.entry(self.config, img, suffix=".npy")

    def get_or_compute(self, img: np.ndarray, compute: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        path = self.path(img)
        value = self.disk.load_array(path)
        if value is not None:
            if self.valid is None or self.valid(value):
                self.hits += 1
                return value
            self.disk.discard(path)
        value = np.asarray(compute(img))
        self.misses += 1
        self.disk.store_array(path, value, self.config)
        return value
