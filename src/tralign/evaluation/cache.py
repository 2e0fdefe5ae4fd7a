"""Prepared images (features, embeddings...) kept for reuse: in memory, bounded by bytes, and
optionally on disk, content-addressed.

* :class:`MemoryCache` is an LRU bounded by the bytes of what it holds (``max_bytes``,
  default :data:`~tralign.evaluation.options.DEFAULT_MEMORY_BYTES`), so that a run's memory
  stays flat however many pairs it has; the work list orders pairs so that an image's pairs
  come together (:func:`tralign.evaluation.worklist.locality_indices`), which keeps the hit
  rate high under that bound.
* :class:`DiskCache` (``tralign evaluate --cache DIR``) keeps what ``prepare`` returned under
  ``DIR/<config hash>/<pixel hash>.pkl``, keyed by the loaded pixels and the method's
  configuration, so another run, another method spelling or another data set that holds
  the same picture reuses it. Entries are pickles: **only point ``--cache`` at a folder you
  own**, never at files from elsewhere (unpickling runs code). Each entry carries a
  SHA-256 of its payload; a damaged or truncated entry is detected, recomputed and
  rewritten, never trusted. Writes are atomic (temporary file + rename).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import shutil
import tempfile
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tralign.evaluation.options import DEFAULT_MEMORY_BYTES

_MAGIC = b"TRALIGN-PREPARED-1\n"


def nbytes(obj: Any, _depth: int = 0) -> int:
    """Approximate memory held by a prepared object: its arrays and tensors, recursively."""
    if _depth > 6 or obj is None:
        return 0
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes)
    if hasattr(obj, "element_size") and hasattr(obj, "nelement"):  # a torch tensor, without importing torch
        return int(obj.element_size() * obj.nelement())
    if isinstance(obj, (bytes, bytearray, str)):
        return len(obj)
    if isinstance(obj, dict):
        return 64 + sum(nbytes(v, _depth + 1) for v in obj.values())
    if isinstance(obj, (list, tuple, set, frozenset)):
        return 64 + sum(nbytes(v, _depth + 1) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return 64 + sum(nbytes(getattr(obj, f.name), _depth + 1) for f in dataclasses.fields(obj))
    if hasattr(obj, "__dict__"):
        return 64 + sum(nbytes(v, _depth + 1) for v in vars(obj).values())
    return 64


@dataclass
class CacheStats:
    """What a :class:`MemoryCache` holds (``bytes``), held at most (``peak_bytes``) and dropped for room."""

    evictions: int = 0
    bytes: int = 0
    peak_bytes: int = 0


class MemoryCache:
    """A least-recently-used mapping whose values' total :func:`nbytes` stays under ``max_bytes``.

    An item larger than the whole bound is handed back but not kept.
    """

    def __init__(self, max_bytes: int = DEFAULT_MEMORY_BYTES, size_of: Callable[[Any], int] = nbytes):
        if max_bytes < 0:
            raise ValueError("max_bytes must be >= 0")
        self.max_bytes = max_bytes
        self.size_of = size_of
        self.stats = CacheStats()
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()

    def __contains__(self, key: Hashable) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: Hashable) -> Any | None:
        item = self._items.get(key)
        if item is None:
            return None
        self._items.move_to_end(key)
        return item[0]

    def discard(self, key: Hashable) -> None:
        """Forget ``key`` (e.g. an image that no remaining pair needs)."""
        item = self._items.pop(key, None)
        if item is not None:
            self.stats.bytes -= item[1]

    def put(self, key: Hashable, value: Any) -> None:
        size = self.size_of(value)
        if key in self._items:
            self.stats.bytes -= self._items.pop(key)[1]
        if size > self.max_bytes:
            return
        while self._items and self.stats.bytes + size > self.max_bytes:
            _, (_, old) = self._items.popitem(last=False)
            self.stats.bytes -= old
            self.stats.evictions += 1
        self._items[key] = (value, size)
        self.stats.bytes += size
        self.stats.peak_bytes = max(self.stats.peak_bytes, self.stats.bytes)


def pixel_hash(img: np.ndarray) -> str:
    """SHA-256 of the pixels, shape and dtype: the same picture under any path is one entry."""
    h = hashlib.sha256(f"{img.shape}|{img.dtype}|".encode())
    h.update(np.ascontiguousarray(img).data)
    return h.hexdigest()


def config_hash(config: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:20]


class DiskCache:
    """Prepared images on disk under ``root``; see the module docstring for the trust model."""

    def __init__(self, root: str | Path):
        self.root = Path(root).expanduser()

    def entry(self, config: dict[str, Any], img: np.ndarray) -> Path:
        key = pixel_hash(img)
        return self.root / config_hash(config) / key[:2] / f"{key}.pkl"

    def load(self, path: Path) -> Any | None:
        """The stored object, or None when absent or damaged (a damaged entry is removed)."""
        try:
            data = path.read_bytes()
        except OSError:
            return None
        header = len(_MAGIC) + 32
        if len(data) >= header and data.startswith(_MAGIC):
            digest, payload = data[len(_MAGIC) : header], data[header:]
            if hashlib.sha256(payload).digest() == digest:
                try:
                    value = pickle.loads(payload)
                except Exception:  # a checksum-valid payload from another version of the code
                    pass
                else:
                    return value
        path.unlink(missing_ok=True)
        return None

    def store(self, path: Path, value: Any, config: dict[str, Any]) -> None:
        payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            described = path.parent.parent / "config.json"
            if not described.exists():
                _atomic_write(described, json.dumps(config, sort_keys=True, default=str, indent=1).encode())
            _atomic_write(path, _MAGIC + hashlib.sha256(payload).digest() + payload)
        except OSError:
            pass  # a full or read-only disk costs speed, not correctness

    def usage(self) -> list[dict[str, Any]]:
        """Per configuration: entries, bytes and the method configuration that made them."""
        rows = []
        for folder in sorted(p for p in self.root.glob("*") if p.is_dir()) if self.root.is_dir() else []:
            files = list(folder.rglob("*.pkl"))
            try:
                config = json.loads((folder / "config.json").read_text())
            except (OSError, ValueError):
                config = {}
            rows.append(
                {
                    "config_hash": folder.name,
                    "entries": len(files),
                    "bytes": sum(f.stat().st_size for f in files),
                    "class": config.get("class", "?"),
                    "config": config,
                }
            )
        return rows

    def clear(self) -> int:
        """Remove every entry; returns the bytes freed. Only tralign's own folders are touched."""
        freed = 0
        for row in self.usage():
            freed += row["bytes"]
            shutil.rmtree(self.root / row["config_hash"], ignore_errors=True)
        return freed


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
