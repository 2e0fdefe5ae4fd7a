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
  rewritten, never trusted. Writes are atomic (temporary file + rename). The key holds a
  version of the code (:func:`code_version`), so an entry that an older tralign wrote (a
  checksum-valid object of another shape) is never read. The folder is marked as tralign's
  (:data:`MARKER`) when the first entry is written; ``tralign cache clear`` refuses a folder
  without the mark and removes only files named as entries are, never anything else.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pickle
import re
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tralign.errors import ConfigError
from tralign.evaluation.options import DEFAULT_MEMORY_BYTES
from tralign.files import atomic_write, code_version, read_entry, write_entry

if TYPE_CHECKING:
    import numpy as np


def nbytes(obj: Any, _depth: int = 0) -> int:
    """Approximate memory held by a prepared object: its arrays and tensors, recursively."""
    import numpy as np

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
    import numpy as np

    h = hashlib.sha256(f"{img.shape}|{img.dtype}|".encode())
    h.update(np.ascontiguousarray(img).data)
    return h.hexdigest()


def config_hash(config: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:20]


#: The file that marks a folder as a tralign cache (the Cache Directory Tagging format, so
#: backup tools skip it too); ``clear`` refuses a folder without it.
MARKER = "CACHEDIR.TAG"
_MARKER_TEXT = (
    "Signature: 8a477f597d28d172789f06886806bc55\n"
    "# This file marks a tralign cache folder (tralign evaluate --cache).\n"
    "# 'tralign cache clear' removes only the entries tralign wrote here; other files are left alone.\n"
)
#: what tralign writes in a cache folder: <config hash>/<2 hex>/<pixel hash>.pkl|.npy (and
#: their temporary files), <config hash>/config.json
_CONFIG_DIR = re.compile(r"[0-9a-f]{20}")
_SHARD_DIR = re.compile(r"[0-9a-f]{2}")
_ENTRY = re.compile(r"\.?(?P<key>[0-9a-f]{64})\.(?:pkl|npy)(?:\.[^/]*\.tmp)?")
_CONFIG_FILE = re.compile(r"\.?config\.json(?:\.[^/]*\.tmp)?")


class DiskCache:
    """Prepared images on disk under ``root``; see the module docstring for the trust model."""

    def __init__(self, root: str | Path):
        self.root = Path(root).expanduser()

    def entry(self, config: dict[str, Any], img: np.ndarray, suffix: str = ".pkl") -> Path:
        key = pixel_hash(img)
        return self.root / config_hash({"config": config, "code_version": code_version()}) / key[:2] / f"{key}{suffix}"

    def _payload(self, path: Path) -> bytes | None:
        """The checked payload of an entry, or None when absent or damaged (a damaged entry is removed)."""
        payload, damaged = read_entry(path)
        if damaged:
            self.discard(path)
        return payload

    def discard(self, path: Path) -> None:
        """Forget an entry that cannot be used (damaged, or not what its reader expects)."""
        path.unlink(missing_ok=True)

    def load(self, path: Path) -> Any | None:
        """The stored object, or None when absent or damaged (a damaged entry is removed)."""
        payload = self._payload(path)
        if payload is None:
            return None
        try:
            value = pickle.loads(payload)
        except Exception:  # a checksum-valid payload from another version of the code
            self.discard(path)
            return None
        return value

    def store(self, path: Path, value: Any, config: dict[str, Any]) -> None:
        self._store_payload(path, pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL), config)

    def _store_payload(self, path: Path, payload: bytes, config: dict[str, Any]) -> None:
        try:
            self.mark()
            path.parent.mkdir(parents=True, exist_ok=True)
            described = path.parent.parent / "config.json"
            if not described.exists():
                atomic_write(described, json.dumps(config, sort_keys=True, default=str, indent=1).encode())
            write_entry(path, payload)
        except OSError:
            pass  # a full or read-only disk costs speed, not correctness

    def mark(self) -> None:
        """Mark ``root`` as a tralign cache folder (once)."""
        marker = self.root / MARKER
        if not marker.is_file():
            self.root.mkdir(parents=True, exist_ok=True)
            atomic_write(marker, _MARKER_TEXT.encode())

    def is_marked(self) -> bool:
        try:
            return "tralign cache folder" in (self.root / MARKER).read_text(errors="replace")[:4096]
        except OSError:
            return False

    def _config_dirs(self) -> list[Path]:
        if not self.root.is_dir():
            return []
        return sorted(p for p in self.root.iterdir() if _CONFIG_DIR.fullmatch(p.name) and p.is_dir() and not p.is_symlink())

    @staticmethod
    def _entries(folder: Path) -> list[Path]:
        """The files in a configuration folder that are named as tralign names its entries."""
        found = []
        for shard in folder.iterdir():
            if _SHARD_DIR.fullmatch(shard.name) and shard.is_dir() and not shard.is_symlink():
                found += [f for f in shard.iterdir() if _ENTRY.fullmatch(f.name) and f.is_file() and not f.is_symlink()]
        return found

    def usage(self) -> list[dict[str, Any]]:
        """Per configuration: entries, bytes and the method configuration that made them."""
        rows = []
        for folder in self._config_dirs():
            files = self._entries(folder)
            try:
                config = json.loads((folder / "config.json").read_text())
            except (OSError, ValueError, RecursionError):
                config = {}
            config = config if isinstance(config, dict) else {}
            rows.append(
                {
                    "config_hash": folder.name,
                    "entries": sum(f.suffix in (".pkl", ".npy") and not f.name.startswith(".") for f in files),
                    "bytes": sum(f.stat().st_size for f in files),
                    "class": config.get("class", "?"),
                    "config": config,
                }
            )
        return rows

    def clear(self) -> int:
        """Remove every entry; returns the bytes freed.

        Only a folder marked as tralign's (:data:`MARKER`) is touched, and in it only the files
        named as tralign names what it writes; folders are removed only once empty. Anything
        else in the folder (a user's files, another tool's) is left alone.
        """
        if not self.root.is_dir():
            return 0
        if not self.is_marked():
            raise ConfigError(
                f"{self.root}: not a tralign cache folder (no {MARKER} that tralign wrote there); nothing removed. "
                "Delete it yourself if it is one"
            )
        freed = 0
        for folder in self._config_dirs():
            for entry in self._entries(folder):
                freed += entry.stat().st_size
                entry.unlink(missing_ok=True)
            for item in folder.iterdir():
                if _CONFIG_FILE.fullmatch(item.name) and item.is_file() and not item.is_symlink():
                    item.unlink(missing_ok=True)
                elif _SHARD_DIR.fullmatch(item.name) and item.is_dir() and not item.is_symlink():
                    _remove_if_empty(item)
            _remove_if_empty(folder)
        return freed


def _remove_if_empty(folder: Path) -> None:
    try:
        folder.rmdir()
    except OSError:  # not empty: something that is not tralign's is in it
        pass
