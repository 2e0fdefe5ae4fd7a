"""A small on-disk cache for per-image results that are slow to compute (Selective Search
boxes), keyed by the image's pixel content, the configuration that produced them and the
version of the code (:func:`tralign.files.code_version`).

The folder is ``$TRALIGN_CACHE`` when set, else ``~/.cache/tralign``. Entries are checksummed
as the evaluation's disk cache's are (:func:`tralign.files.write_entry`): a ``.npy`` payload
(never a pickle) behind a SHA-256 of it, written atomically, at
``<namespace>/<config hash>/<2 hex>/<pixel hash>.npy``. A damaged, truncated or empty entry,
or one whose array fails the reader's check (``valid``: e.g. NaN boxes), is removed,
recomputed and rewritten, never trusted.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tralign.files import code_version, read_entry, write_entry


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
        self.folder = (root or cache_root()) / namespace
        described = json.dumps({"config": config, "code_version": code_version()}, sort_keys=True, default=str)
        self._config_dir = self.folder / hashlib.sha256(described.encode()).hexdigest()[:20]
        self.valid = valid
        self.hits = 0
        self.misses = 0

    def path(self, img: np.ndarray) -> Path:
        digest = hashlib.sha256(f"{img.shape}|{img.dtype}|".encode())
        digest.update(np.ascontiguousarray(img).data)
        key = digest.hexdigest()
        return self._config_dir / key[:2] / f"{key}.npy"

    def _load(self, path: Path) -> np.ndarray | None:
        payload, damaged = read_entry(path)
        value = None
        if payload is not None:
            try:
                value = np.load(io.BytesIO(payload), allow_pickle=False)
            except (OSError, ValueError, EOFError):
                damaged = True
        if value is not None and self.valid is not None and not self.valid(value):
            value, damaged = None, True
        if damaged:
            try:
                path.unlink(missing_ok=True)
            except OSError:  # a read-only shared cache: recompute without removing, as writes do
                pass
        return value

    def get_or_compute(self, img: np.ndarray, compute: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        path = self.path(img)
        value = self._load(path)
        if value is not None:
            self.hits += 1
            return value
        value = np.asarray(compute(img))
        self.misses += 1
        buffer = io.BytesIO()
        np.save(buffer, value, allow_pickle=False)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_entry(path, buffer.getvalue())
        except OSError:
            pass  # a full or read-only disk costs speed, not correctness
        return value
