"""GRIEF: a BRIEF descriptor whose pixel-pair comparisons can be replaced (Krajník et al.,
ECMR 2015 / RAS 2016), so that an evolved set of comparisons (``tralign evolve``) or a
published one can be used in place of BRIEF's random pattern.

The descriptor works as OpenCV's BRIEF does: the image is smoothed by a 9x9 box sum, and
bit ``i`` of a keypoint at ``(x, y)`` is ``S(x + x1_i, y + y1_i) < S(x + x2_i, y + y2_i)``;
bits are packed most significant first, 256 comparisons in 32 bytes. With BRIEF's own
comparisons (``brief_comparisons()``, read back from the installed OpenCV) the descriptors
are OpenCV's BRIEF descriptors bit for bit.

Comparisons files use GRIEF's text format: one comparison per line, ``x1 y1 x2 y2``
(integer offsets from the keypoint, x to the right, y down). Files with more than 256 lines
(GRIEF's tool keeps 512) use their first 256, as GRIEF's 32-byte descriptor does.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tralign.errors import ConfigError, DataError
from tralign.files import read_json, read_text

N_BITS = 256
KERNEL_SIZE = 9  # box-sum smoothing, as OpenCV's BRIEF
HALF_KERNEL = KERNEL_SIZE // 2
#: OpenCV's BRIEF drops keypoints closer than PATCH_SIZE/2 + KERNEL_SIZE/2 = 28 px to the border
BRIEF_BORDER = 48 // 2 + HALF_KERNEL
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


# --- comparisons files -----------------------------------------------------------------


def read_comparisons(path: str | Path) -> np.ndarray:
    """An ``(n, 4)`` int array ``x1 y1 x2 y2`` from a GRIEF-format text file."""
    path = Path(path)
    lines = read_text(path, what="comparisons file").splitlines()
    rows = []
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = text.split()
        try:
            values = [int(f) for f in fields]
        except ValueError:
            raise DataError(f"expected 4 integers 'x1 y1 x2 y2', got {line.strip()!r}", path=path, line=number) from None
        if len(values) != 4:
            raise DataError(f"expected 4 integers 'x1 y1 x2 y2', got {len(values)}", path=path, line=number)
        check_offsets(values, path, number)
        rows.append(values)
    if len(rows) < N_BITS:
        raise DataError(f"{len(rows)} comparisons; a GRIEF descriptor needs {N_BITS}", path=path)
    return np.asarray(rows, dtype=np.int32)


#: The farthest a comparison may reach from its keypoint, in px. GRIEF's patch is 48x48 (and
#: ``tralign evolve`` keeps within 25 px); keypoints closer to the border than the reach are
#: dropped, so a 5000 px offset left no keypoint at all and made every pair "no estimate".
MAX_OFFSET = 64


def check_offsets(values: list[int], path: Path, line: int) -> None:
    """A DataError with the line unless every offset lies within :data:`MAX_OFFSET` px."""
    far = max(abs(v) for v in values)
    if far > MAX_OFFSET:
        raise DataError(
            f"offset {far} px is beyond the {MAX_OFFSET} px a comparison may reach (GRIEF's patch is 48x48 px)",
            path=path,
            line=line,
        )


def write_comparisons(path: str | Path, comparisons: np.ndarray) -> None:
    """Write ``(n, 4)`` comparisons in GRIEF's text format (``x1 y1 x2 y2`` per line)."""
    comparisons = np.asarray(comparisons, dtype=np.int64)
    if comparisons.ndim != 2 or comparisons.shape[1] != 4:
        raise ConfigError(f"comparisons must have shape (n, 4), not {comparisons.shape}")
    Path(path).write_text("".join(f"{a} {b} {c} {d}\n" for a, b, c, d in comparisons.tolist()))


def resolve_comparisons(spec: str | Path) -> Path:
    """A comparisons file from a path or the name of a shipped model folder (``grief-michigan``)."""
    text = str(spec)
    shipped = MODELS_DIR / text / "comparisons.txt"
    if "/" not in text and shipped.is_file():
        return shipped
    path = Path(text)
    if path.is_dir():
        path = path / "comparisons.txt"
    if not path.is_file():
        known = sorted(p.parent.name for p in MODELS_DIR.glob("grief-*/comparisons.txt"))
        raise ConfigError(f"no comparisons file {text!r}: give a file (x1 y1 x2 y2 per line) or one of {', '.join(known)}")
    return path


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --- the descriptor --------------------------------------------------------------------


def box_sums(gray: np.ndarray) -> np.ndarray:
    """9x9 box sums at every pixel; outside the image the border is replicated.

    81 * 255 fits in uint16, and half the bytes of int32 make the random gathers of
    ``describe_sums`` markedly faster (they are memory-bound).
    """
    if gray.dtype != np.uint8:
        raise ConfigError(f"GRIEF describes 8-bit grayscale images, not {gray.dtype}")
    return cv2.boxFilter(gray, cv2.CV_16U, (KERNEL_SIZE, KERNEL_SIZE), normalize=False, borderType=cv2.BORDER_REPLICATE)


def border_for(comparisons: np.ndarray) -> int:
    """Keypoints closer than this to the border are dropped: every box must lie inside."""
    reach = int(np.abs(comparisons).max()) if len(comparisons) else 0
    return max(BRIEF_BORDER, reach + HALF_KERNEL)


def inside(xy: np.ndarray, shape: tuple[int, int], border: int) -> np.ndarray:
    """OpenCV's ``KeyPointsFilter::runByImageBorder`` rule: ``border <= x < width - border``."""
    h, w = shape
    return (xy[:, 0] >= border) & (xy[:, 0] < w - border) & (xy[:, 1] >= border) & (xy[:, 1] < h - border)


def describe_sums(sums: np.ndarray, xy: np.ndarray, comparisons: np.ndarray) -> np.ndarray:
    """Bits (n_keypoints, n_comparisons) as bool, for keypoints inside ``border_for(comparisons)``.

    Inside that border every box centre is within the image (a keypoint rounded up to the far
    border still leaves ``HALF_KERNEL`` px), so the gathers below need no bounds check.
    """
    h, w = sums.shape
    index = np.int32 if h * w < 2**31 else np.int64
    # OpenCV rounds the keypoint as (int)(x + 0.5); positions are >= 0 here
    px = np.floor(xy[:, 0] + 0.5).astype(index)
    py = np.floor(xy[:, 1] + 0.5).astype(index)
    centre = py * w + px
    flat = sums.ravel()
    # A row-major image turns every (dx, dy) offset into one flat offset: two gathers do it all.
    first = (comparisons[:, 1] * w + comparisons[:, 0]).astype(index)
    second = (comparisons[:, 3] * w + comparisons[:, 2]).astype(index)
    bits = np.empty((len(centre), len(comparisons)), bool)
    # In chunks, so the temporaries stay under glibc's mmap threshold (128 KiB): larger ones
    # are fresh mmaps, page-faulted on every call (benchmarks/grief_speed.py measures the cost).
    step = max(1, 16384 // max(len(comparisons), 1))
    for start in range(0, len(centre), step):
        c = centre[start : start + step, None]
        bits[start : start + step] = np.take(flat, c + first[None, :]) < np.take(flat, c + second[None, :])
    return bits


class GriefExtractor:
    """A descriptor extractor with OpenCV's ``compute(image, keypoints)`` interface.

    It drops keypoints too close to the border (as OpenCV's BRIEF does) and returns the
    survivors in input order with their 32-byte descriptors.
    """

    def __init__(self, comparisons: np.ndarray):
        comparisons = np.asarray(comparisons, dtype=np.int32)
        if comparisons.ndim != 2 or comparisons.shape[1] != 4 or len(comparisons) < N_BITS:
            raise ConfigError(f"a GRIEF descriptor needs ({N_BITS}, 4) comparisons, not {comparisons.shape}")
        self.comparisons = comparisons[:N_BITS]
        self.border = border_for(self.comparisons)

    def compute(self, gray: np.ndarray, keypoints: list[Any]) -> tuple[list[Any], np.ndarray | None]:
        if not keypoints:
            return [], None
        xy = cv2.KeyPoint_convert(keypoints).astype(np.float64)
        keep = np.flatnonzero(inside(xy, gray.shape[:2], self.border))
        if len(keep) == 0:
            return [], None
        bits = describe_sums(box_sums(gray), xy[keep], self.comparisons)
        return [keypoints[i] for i in keep], np.packbits(bits, axis=1)


@lru_cache(maxsize=16)
def _load(path: str) -> np.ndarray:
    return read_comparisons(path)


def load_comparisons(spec: str | Path) -> tuple[np.ndarray, Path | None]:
    """Comparisons and their file from a path, a shipped name, or ``"brief"`` (no file:
    OpenCV's BRIEF pattern)."""
    if str(spec) == "brief":
        return brief_comparisons(), None
    path = resolve_comparisons(spec)
    return _load(str(path.resolve())), path


def comparisons_info(spec: str | Path) -> dict[str, Any]:
    """What a run records about its comparisons: the file's hash and its training set."""
    _, path = load_comparisons(spec)
    if path is None:
        return {"comparisons_sha256": "", "trained_on": "nothing (OpenCV's BRIEF pattern)"}
    meta = path.parent / "training.json"
    info = read_json(meta, what="training record") if meta.is_file() else {}
    trained_on = info.get("trained_on", "unknown") if isinstance(info, dict) else "unknown"
    return {"comparisons_sha256": file_sha256(path), "trained_on": str(trained_on)}


# --- BRIEF's own pattern, read back from OpenCV -------------------------------------------


@lru_cache(maxsize=1)
def brief_comparisons() -> np.ndarray:
    """OpenCV's BRIEF-32 comparisons as ``(256, 4)`` ``x1 y1 x2 y2``, found by probing.

    A single bright pixel at offset ``d`` from a keypoint on a dark image sets bit ``i`` iff
    ``d`` lies in the second box of comparison ``i`` but not in its first; a dark pixel on a
    bright image does the reverse. The boxes are 9x9, so the sets found give their centres
    (when the two boxes overlap, only the far edges of the difference are full edges).
    """
    reach = 24 + HALF_KERNEL + 2  # BRIEF's offsets stay within its 48-px patch
    span = 2 * reach + 1
    offsets = [(dx, dy) for dy in range(-reach, reach + 1) for dx in range(-reach, reach + 1)]
    # one probe per cell: a probe is within `reach` of its keypoint and more than `reach`
    # from any other, whose boxes reach at most 28 px
    cell, margin = span, BRIEF_BORDER
    cols = int(np.ceil(np.sqrt(len(offsets))))
    rows = int(np.ceil(len(offsets) / cols))
    brief = cv2.xfeatures2d.BriefDescriptorExtractor_create(32)
    sets = []
    for bright in (True, False):
        img = np.full((rows * cell + 2 * margin, cols * cell + 2 * margin), 0 if bright else 255, np.uint8)
        kps = []
        for k, (dx, dy) in enumerate(offsets):
            cx, cy = margin + (k % cols) * cell + cell // 2, margin + (k // cols) * cell + cell // 2
            img[cy + dy, cx + dx] = 255 if bright else 0
            kps.append(cv2.KeyPoint(float(cx), float(cy), 7.0, -1, 0, 0, k))
        out_kps, desc = brief.compute(img, kps)
        assert desc is not None and len(out_kps) == len(offsets)
        bits = np.unpackbits(desc, axis=1).astype(bool)  # (n_offsets, 256)
        order = np.array([kp.class_id for kp in out_kps])
        sets.append((np.array(offsets)[order], bits))
    (off2, bits2), (off1, bits1) = sets  # bright probes find box 2, dark probes box 1
    comparisons = np.zeros((N_BITS, 4), np.int32)
    for i in range(N_BITS):
        only2, only1 = off2[bits2[:, i]], off1[bits1[:, i]]
        if len(only2) == 0:  # both boxes identical: a constant bit
            continue
        for axis in (0, 1):
            c2 = _box_centre(only2[:, axis], only1[:, axis])
            c1 = _box_centre(only1[:, axis], only2[:, axis])
            comparisons[i, 2 + axis], comparisons[i, axis] = c2, c1
    return comparisons


def _box_centre(mine: np.ndarray, other: np.ndarray) -> int:
    """Centre along one axis of a 9-wide box, given where it differs from the other box."""
    lo, hi = int(mine.min()), int(mine.max())
    if hi - lo + 1 == KERNEL_SIZE or len(other) == 0:
        return (lo + hi) // 2
    # a partial extent: the edge away from the other box is this box's own edge
    return hi - HALF_KERNEL if mine.mean() > other.mean() else lo + HALF_KERNEL
