"""A small on-disk cache for per-image results that are slow to compute (Selective Search
boxes), keyed by the image's pixel content and the configuration that produced them.

The folder is ``$TRALIGN_CACHE`` when set, else ``~/.cache/tralign``. Entries are ``.npy``
files written atomically (temporary file + rename), so concurrent runs and interrupted
runs never leave a half-written entry; a corrupt entry is recomputed.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def cache_root() -> Path:
    env = os.environ.get("TRALIGN_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "tralign"


def image_hash(img: np.ndarray) -> str:
    """Hash of the pixels, shape and dtype: the same picture under any path shares an entry."""
    h = hashlib.sha1()
    h.update(f"{img.shape}|{img.dtype}".encode())
    h.update(np.ascontiguousarray(img).data)
    return h.hexdigest()


def config_hash(config: dict[str, Any]) -> str:
    return hashlib.sha1(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


class ArrayCache:
    """``get_or_compute(img, compute)``: an array per (namespace, config, image content)."""

    def __init__(self, namespace: str, config: dict[str, Any], root: Path | None = None):
        self.config = config
        self.folder = (root or cache_root()) / namespace / config_hash(config)
        self.hits = 0
        self.misses = 0

    def path(self, img: np.ndarray) -> Path:
        key = image_hash(img)
        return self.folder / key[:2] / f"{key}.npy"

    def get_or_compute(self, img: np.ndarray, compute: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        path = self.path(img)
        if path.is_file():
            try:
                value = np.load(path, allow_pickle=False)
                self.hits += 1
                return value
            except (OSError, ValueError):
                pass  # unreadable entry: fall through and overwrite it
        value = np.asarray(compute(img))
        self.misses += 1
        self._write(path, value)
        return value

    def _write(self, path: Path, value: np.ndarray) -> None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            info = self.folder / "config.json"
            if not info.exists():
                info.write_text(json.dumps(self.config, sort_keys=True, default=str, indent=1))
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, value, allow_pickle=False)
            os.replace(tmp, path)
        except OSError:
            # A read-only or full disk costs speed, not correctness: keep going uncached.
            pass
