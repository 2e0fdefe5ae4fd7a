"""Experiences of a map: later images of its places, each with tralign's offset to the taught image.

A map folder (any layout :meth:`tralign.Map.from_folder` reads) may hold::

    experiences/experiences.csv          one row per experience (the index; a human can read it)
    experiences/<label>/<place>.png      its image (lossless), <place> = the place index, 6 digits
                                         (``<label>/<traversal>/<place>.png`` when another
                                         traversal's experience of that label and place has it)

with the columns

==============  =====================================================================================
traversal       the taught traversal the experience belongs to ("" for a layout with only one)
place           index of the map place (0 = nearest the start)
distance_m      that place's distance along the taught path (checked on reading)
label           the experience's name (a repeat: ``repeat-20270102T1015Z``; letters, digits, ``._-``)
offset_px       ``x_experience - x_taught`` in pixels: the estimate tralign made when it was added
confidence      that estimate's confidence (empty: none)
method          the method spec that made it
image           the image file, relative to the map folder
added           when (UTC, ISO 8601)
==============  =====================================================================================

``offset_px`` is never ground truth: :meth:`tralign.Map.add_experience` takes the shift a
method estimated (a live image aligned against the taught image, or against the map with its
experiences, which chains to the taught image). Writes are atomic (a temporary file renamed
over the target): each image, then the index, so a reader or a crash never sees half a file,
and an index never names an image that is not there yet.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tralign.errors import DataError
from tralign.files import atomic_write

if TYPE_CHECKING:
    import numpy as np

#: a :class:`tralign.Map` (not imported: this format sits below the API, which reads it)
Map = Any

FOLDER = "experiences"
INDEX = "experiences.csv"
COLUMNS = ["traversal", "place", "distance_m", "label", "offset_px", "confidence", "method", "image", "added"]
LABEL = re.compile(r"^[A-Za-z0-9._-]{1,80}$")


@dataclass
class Experience:
    """A later image of one map place and ``offset = x_experience - x_taught`` (px, tralign's estimate)."""

    label: str
    offset: float
    path: Path | None = None
    image: np.ndarray | None = field(default=None, repr=False)
    confidence: float | None = None
    method: str = ""
    added: str = ""

    def load(self, color: bool = False) -> np.ndarray:
        if self.image is not None:  # checked by Map.add_experience
            from tralign.images import as_channels

            return as_channels(self.image, color)
        if self.path is None:
            raise DataError(f"experience {self.label} has neither an image nor a path")
        from tralign.images import load_image

        return load_image(self.path, color=color)


def check_label(label: str) -> str:
    if not LABEL.fullmatch(label):
        raise DataError(f"experience label {label!r}: use 1-80 letters, digits, '.', '_' or '-'")
    return label


def check_offset(offset: Any, width: int | None = None) -> float:
    """``offset`` as a float: finite, and with ``width`` (the experience image's, px) within it (:func:`no_overlap`)."""
    if offset is None or isinstance(offset, bool):
        raise DataError("an experience needs the offset tralign estimated (the estimate had no shift)")
    value = float(offset)
    if not math.isfinite(value):
        raise DataError(f"experience offset {offset!r} is not a finite number")
    if width is not None and (why := no_overlap(value, width)):
        raise DataError(f"experience offset {offset!r} px {why}")
    return value


def no_overlap(offset: float, width: int) -> str:
    """Why ``offset`` cannot be an estimate between two images ``width`` px wide ("" when it can).

    At ``|offset| >= width`` the experience and the taught image share no column: no method
    aligned one against the other, so the number is not tralign's estimate. Such an offset
    (1e308 was accepted) put its view's evidence off the fused shift axis, where ``multi``
    dropped it silently while the view's weight still counted against the agreement (a
    correct estimate's confidence halved)."""
    if abs(offset) < width:
        return ""
    return (
        f"has no column in common with the {width} px wide image (an estimate of one image against the "
        f"other is within +-{width} px)"
    )


def now_label(prefix: str = "repeat") -> str:
    return f"{prefix}-{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}"


def add(
    map_: Map, index: int, image: np.ndarray, offset: float | None, label: str, confidence: float | None, method: str
) -> Experience:
    """:meth:`tralign.Map.add_experience` once the image is checked: the experience, added to place ``index``."""
    if not 0 <= index < len(map_.places):
        raise DataError(f"place {index} is not in the map ({len(map_.places)} places)")
    label = check_label(label)
    if any(e.label == label for e in map_.places[index].experiences):
        raise DataError(f"place {index} already has an experience {label!r}")
    exp = Experience(
        label,
        check_offset(offset, image.shape[1]),
        image=image,
        confidence=None if confidence is None else float(confidence),
        method=method,
        added=datetime.now(UTC).isoformat(timespec="seconds"),
    )
    map_.places[index].experiences.append(exp)
    return exp


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, data)  # a failed write leaves no temporary file behind


def _check_index(index: Path) -> bool:
    """Whether the index exists; a DataError when something else than a file has its name (a
    folder, a FIFO, a device, a dangling link): reading took it for no experiences, and saving
    then replaced the user's entry with a new index."""
    if not os.path.lexists(index):
        return False
    if not index.is_file():
        raise DataError("the experiences index is not a regular file", path=index)
    return True


def save(map_: Map, folder: Path) -> Path:
    """Write every experience of ``map_`` under ``folder/experiences`` (images first, then the index).

    Rows of other traversals already in the index are kept; this traversal's rows are replaced.
    """
    root = Path(folder) / FOLDER
    index = root / INDEX
    kept = [row for _, row in _read_rows(index) if row["traversal"] != map_.traversal] if _check_index(index) else []
    try:
        return _save(map_, Path(folder), index, kept)
    except OSError as err:  # a read-only folder, a full disk, a file where a label's folder goes
        # a rename names the temporary file first and the target second: the target is the user's
        named = getattr(err, "filename2", None) or err.filename
        where = Path(named) if named else root
        raise DataError(f"cannot save the experiences: {err.strerror or err}", path=where) from None


def _save(map_: Map, folder: Path, index: Path, kept: list[dict[str, str]]) -> Path:
    import cv2

    # Another traversal's experience of the same label and place index would otherwise share the
    # image file, and this save would overwrite it (its row would then name this image).
    claimed = {Path(row["image"]).as_posix() for row in kept}
    rows = []
    for place in map_.places:
        for exp in place.experiences:
            rel = _image_path(map_.traversal, exp.label, place.index, claimed)
            claimed.add(rel.as_posix())
            target = Path(folder) / rel
            if exp.path is None or Path(exp.path).resolve() != target.resolve():
                ok, png = cv2.imencode(".png", exp.load(color=True))
                if not ok:
                    raise DataError(f"experience {exp.label} at place {place.index}: cannot encode PNG", path=target)
                _write_atomic(target, png.tobytes())
                exp.path, exp.image = target, None
            rows.append(
                {
                    "traversal": map_.traversal,
                    "place": str(place.index),
                    "distance_m": repr(float(place.distance)),
                    "label": exp.label,
                    "offset_px": repr(float(exp.offset)),
                    "confidence": "" if exp.confidence is None else repr(float(exp.confidence)),
                    "method": exp.method,
                    "image": rel.as_posix(),
                    "added": exp.added,
                }
            )
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(kept + rows)
    _write_atomic(index, text.getvalue().encode())
    return index


def _image_path(traversal: str, label: str, place: int, claimed: set[str]) -> Path:
    """``experiences/<label>/<place>.png``, or, when another traversal's row names that file,
    ``experiences/<label>/<traversal>/<place>.png`` (the traversal made a safe file name)."""
    name = f"{place:06d}.png"
    rel = Path(FOLDER) / label / name
    if rel.as_posix() not in claimed:
        return rel
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", traversal).strip(".") or "_"
    rel = Path(FOLDER) / label / safe / name
    n = 1
    while rel.as_posix() in claimed:
        n += 1
        rel = Path(FOLDER) / label / f"{safe}-{n}" / name
    return rel


def _read_rows(index: Path) -> list[tuple[int, dict[str, str]]]:
    """``(line, row)`` of every row of the index (a row with too few or too many values is a DataError)."""
    from tralign.datasets.base import read_text

    reader = csv.reader(io.StringIO(read_text(index)))
    try:
        return _rows(reader, index)
    except csv.Error as err:  # a field over csv's limit (128 KiB), a NUL: a traceback before
        raise DataError(f"not a CSV index: {err}", path=index, line=reader.line_num) from None


def _rows(reader: Any, index: Path) -> list[tuple[int, dict[str, str]]]:
    header: list[str] = next(reader, [])
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise DataError(f"missing column(s) {', '.join(missing)} (expected {', '.join(COLUMNS)})", path=index, line=1)
    rows = []
    for values in reader:
        if not values:
            continue  # a blank line
        # the line the row ends on: counting rows put every row after a blank line at the wrong line
        line = reader.line_num
        if len(values) != len(header):
            # a cut row (DictReader left its last columns None: int(None) was a TypeError traceback), or a longer one
            raise DataError(f"{len(values)} values where the header has {len(header)}", path=index, line=line)
        rows.append((line, dict(zip(header, values, strict=True))))
    return rows


def _width(image: Path) -> int:
    """The width of an experience's image: from its header, else decoded (a DataError naming it when it is no image)."""
    from tralign.images import load_image
    from tralign.images.io import image_header_size

    size = image_header_size(image)
    return size[0] if size is not None else int(load_image(image).shape[1])


def load(map_: Map, folder: Path) -> int:
    """Attach the experiences of ``map_``'s traversal found under ``folder``; how many. A bad row
    is a :class:`DataError` with the index's path and line (nothing is guessed)."""
    from tralign.datasets.base import finite_number

    index = Path(folder) / FOLDER / INDEX
    if not _check_index(index):
        return 0
    count = 0
    for line, row in _read_rows(index):
        if row["traversal"] != map_.traversal:
            continue
        # ASCII digits only: int() also took " 1", "1_0" (10) and "١" (Arabic-Indic one)
        if not re.fullmatch(r"[0-9]+", row["place"]):
            raise DataError(f"place {row['place']!r} is not a whole number", path=index, line=line)
        place = int(row["place"])
        if not 0 <= place < len(map_.places):
            raise DataError(f"place {place} is not in the map ({len(map_.places)} places)", path=index, line=line)
        distance = finite_number(row["distance_m"], "distance_m", index, line)
        if distance is None or abs(distance - map_.places[place].distance) > 1e-6 * max(1.0, abs(distance)):
            raise DataError(
                f"distance_m {row['distance_m']} does not match place {place} at {map_.places[place].distance} m "
                "(the map changed since the experience was added?)",
                path=index,
                line=line,
            )
        offset = finite_number(row["offset_px"], "offset_px", index, line)
        if offset is None:
            raise DataError("offset_px is empty: an experience needs tralign's offset", path=index, line=line)
        relative = Path(row["image"])
        if relative.is_absolute() or ".." in relative.parts:
            # an index is data: it may not make the map read (or a save re-encode) a file of anywhere else
            raise DataError(
                f"image {row['image']!r} is outside the map folder (it must be a path inside it)", path=index, line=line
            )
        image = Path(folder) / relative
        if not image.is_file():
            raise DataError(f"image {row['image']} not found", path=index, line=line)
        if why := no_overlap(offset, _width(image)):
            raise DataError(f"offset_px {row['offset_px']} px {why}", path=index, line=line)
        try:
            label = check_label(row["label"])
        except DataError as err:
            raise DataError(str(err), path=index, line=line) from None
        if any(e.label == label for e in map_.places[place].experiences):
            # as add() refuses it: a row copied twice (two indexes merged) made the place's one image two views
            # (twice its weight in every fusion), and the next save wrote a second copy of the image
            raise DataError(f"place {place} already has an experience {label!r} (an earlier row)", path=index, line=line)
        map_.places[place].experiences.append(
            Experience(
                label,
                offset,
                path=image,
                confidence=finite_number(row["confidence"], "confidence", index, line),
                method=row["method"],
                added=row["added"],
            )
        )
        count += 1
    return count


__all__ = [
    "COLUMNS",
    "FOLDER",
    "INDEX",
    "Experience",
    "check_label",
    "check_offset",
    "load",
    "no_overlap",
    "now_label",
    "save",
]
