"""A residual linear adapter on learned descriptors: ``d' = normalize(d + W d)``.

``W`` is a ``(D, D)`` matrix trained by :mod:`tralign.methods.features.adapter_train` (self-supervised, under
synthetic conditions, on one data set's images); with ``W = 0`` the adapter is the identity on
L2-normalised descriptors. It is applied to the map's and the live image's descriptors alike,
so it changes which keypoints match, never where they are: a shift stays ``x_live - x_map`` in
pixels of the images as given.

An adapter is a folder holding ``weights.npy`` (float32 ``(D, D)``) and ``training.json`` (the
command and recipe that made it). ``adapter=michigan`` names the shipped folder
``src/tralign/models/xfeat-adapter-michigan``; any other value is a folder or ``.npy`` file the
user names.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

import numpy as np

from tralign.errors import ConfigError

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
PREFIX = "xfeat-adapter-"
WEIGHTS = "weights.npy"


def resolve_adapter(spec: str | Path) -> Path:
    """The weights file of a shipped adapter (``michigan`` or ``xfeat-adapter-michigan``), of a
    folder, or a ``.npy`` file; a clear error naming the shipped ones otherwise."""
    text = str(spec)
    if "/" not in text:
        for name in (PREFIX + text, text):
            shipped = MODELS_DIR / name / WEIGHTS
            if shipped.is_file():
                return shipped
    path = Path(text)
    if path.is_dir():
        path = path / WEIGHTS
    if not path.is_file():
        known = sorted(p.parent.name.removeprefix(PREFIX) for p in MODELS_DIR.glob(f"{PREFIX}*/{WEIGHTS}"))
        raise ConfigError(
            f"no adapter {text!r}: give a folder with {WEIGHTS}, a .npy file, or one of {', '.join(known) or '(none)'}"
        )
    return path


@lru_cache(maxsize=8)
def _load(path: str) -> tuple[np.ndarray, str]:
    data = Path(path).read_bytes()
    w = np.load(path, allow_pickle=False)
    if w.ndim != 2 or w.shape[0] != w.shape[1] or not np.all(np.isfinite(w)):
        raise ConfigError(f"adapter {path}: weights must be a finite square matrix, not shape {w.shape}")
    w = np.ascontiguousarray(w, dtype=np.float32)
    w.setflags(write=False)
    return w, hashlib.sha256(data).hexdigest()


def load_adapter(spec: str | Path) -> tuple[np.ndarray, str]:
    """``(W, sha256 of its file)`` of the adapter ``spec`` (see :func:`resolve_adapter`)."""
    return _load(str(resolve_adapter(spec)))


def apply_adapter(descriptors: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``normalize(d + W d)`` for every row ``d`` of ``descriptors`` ``(N, D)``; float32."""
    d = np.asarray(descriptors, dtype=np.float32)
    if d.ndim != 2 or d.shape[1] != weights.shape[0]:
        raise ConfigError(f"adapter of dimension {weights.shape[0]} cannot take descriptors of shape {d.shape}")
    out = d + d @ weights.T
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.ascontiguousarray(out / np.maximum(norm, 1e-12), dtype=np.float32)
