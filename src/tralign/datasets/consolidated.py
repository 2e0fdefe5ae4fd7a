"""The thesis's "Consolidated" layout: traversals x positions with day/transition/night labels.

The thesis evaluated on 179 traversals of one ~30 m path, 32 positions each (768x480
grayscale), hand-annotated with the horizontal displacement of each image relative to a base
image, a day/transition/night label and an "annotator not confident" flag. That data set is
not public; this preset defines a plain layout for it (or any data shaped like it)::

    ROOT/consolidated.csv                 the marker file and ground truth (header required)
    ROOT/images/<traversal>/<position>.<ext>   e.g. images/A000/000.jpg (any image extension;
                                          the position may be zero-padded or not)

``consolidated.csv`` columns (extra columns are ignored):

============  ================================================================================
traversal     traversal id, e.g. ``A000`` (required)
position      place index along the path, integer (required)
displacement  the image's horizontal offset in px relative to the common reference (required
              column; an empty value = not annotated: its pairs load with unknown gt, which
              ``tralign validate`` reports, e.g. frames fresh from ``tralign import-bag``)
condition     ``day`` | ``transition`` | ``night`` (any label is kept as given; default ``all``)
uncertain     annotator not confident: ``1``/``true``/``yes`` (default no)
image         image path relative to ROOT (optional; default the images/ layout above)
============  ================================================================================

Pairs (protocol ``reference``, the thesis's Algorithm 1): at every position, the image of
the reference traversal (``reference``, default the first traversal in sorted order; the
thesis used A000 or A002) is the map and every other traversal's image is the live image;
``gt = displacement_live - displacement_map`` (tralign's ``x_live - x_map``). As in the
thesis, pairs whose live or map annotation is marked uncertain are left out of the
statistics unless ``include_uncertain=True`` (they are then tagged ``uncertain``, so
``tralign summary --by tag`` can separate them). The CSV can also be passed directly.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

from tralign.datasets import LOADERS
from tralign.datasets.base import Dataset, check_position, finite_number
from tralign.errors import ConfigError, DataError
from tralign.files import is_file, open_text, resolve_path
from tralign.images import find_image
from tralign.types import ImageRef, Pair

MARKER = "consolidated.csv"
REQUIRED = ("traversal", "position", "displacement")
TRUE = {"1", "true", "yes", "y", "x", "uncertain"}
FALSE = {"", "0", "false", "no", "n"}


@dataclass(frozen=True)
class Entry:
    traversal: str
    position: int
    displacement: float | None
    condition: str
    uncertain: bool
    image: Path
    line: int


def _csv_path(path: Path) -> Path:
    return path / MARKER if path.is_dir() else path


def _header(path: Path) -> list[str]:
    with open_text(path, what="ground-truth file") as f:
        return [c.strip() for c in (next(csv.reader(f), None) or [])]


def detect(path: Path) -> bool:
    csv_path = _csv_path(path)
    if not csv_path.is_file() or csv_path.suffix.lower() != ".csv":
        return False
    try:
        header = _header(csv_path)
    except (OSError, UnicodeDecodeError, csv.Error, DataError):
        return False
    # A generic manifest names map/live columns; this layout names traversal/position.
    return all(c in header for c in REQUIRED) and "map" not in header and "live" not in header


def _image_for(root: Path, traversal: str, position: int) -> Path | None:
    folder = root / "images" / traversal
    for stem in (f"{position:03d}", f"{position:06d}", f"{position:09d}", f"{position}", f"{position:02d}", f"{position:04d}"):
        found = find_image(folder / stem)
        if found is not None:
            return found
    return None


def _entry(row: dict[str, str], line: int, csv_path: Path, root: Path) -> Entry:
    """One row of ``consolidated.csv`` as an Entry, or the DataError of its first bad field."""
    traversal = (row.get("traversal") or "").strip()
    if not traversal:
        raise DataError("empty traversal", path=csv_path, line=line)
    try:
        position = int((row.get("position") or "").strip())
    except ValueError:
        raise DataError(f"position {row.get('position')!r} is not an integer", path=csv_path, line=line) from None
    check_position(position, csv_path, line)
    displacement = finite_number(row.get("displacement"), "displacement", csv_path, line)
    flag = (row.get("uncertain") or "").strip().lower()
    if flag not in TRUE | FALSE:
        raise DataError(f"uncertain {flag!r} is not one of 0/1/true/false/yes/no", path=csv_path, line=line)
    image_text = (row.get("image") or "").strip()
    found: Path | None = None
    if not image_text:
        found = _image_for(root, traversal, position)
        if found is None:
            raise DataError(
                f"no image for traversal {traversal} position {position} under images/{traversal}/", path=csv_path, line=line
            )
        # the traversal names a folder: 'A000', or '../../elsewhere', which must not leave the root either
        image_text = found.relative_to(root).as_posix()
    resolved = resolve_path(root / image_text)
    if isinstance(resolved, str):
        raise DataError(f"image path {image_text!r} cannot be resolved: {resolved}", path=csv_path, line=line)
    image = found or resolved  # a found image keeps the path it has in the layout
    if not resolved.is_relative_to(root.resolve()):
        raise DataError(f"image path {image_text!r} leaves the data-set root", path=csv_path, line=line)
    if isinstance(exists := is_file(resolved), str):
        raise DataError(f"image path {image_text!r} cannot be read: {exists}", path=csv_path, line=line)
    if not exists:
        raise DataError(f"image {image_text!r} not found", path=csv_path, line=line)
    condition = (row.get("condition") or "").strip() or "all"
    return Entry(traversal, position, displacement, condition, flag in TRUE, image, line)


def read_entries(csv_path: Path, root: Path) -> tuple[list[Entry], list[DataError]]:
    """Rows of ``consolidated.csv``; each bad row becomes a DataError with its line."""
    entries: list[Entry] = []
    problems: list[DataError] = []
    f = open_text(csv_path, what="ground-truth file")  # a byte-order mark is not part of a column name
    with f:
        reader = csv.DictReader(f)
        try:
            header = reader.fieldnames
        except (csv.Error, UnicodeDecodeError) as err:
            raise DataError(f"unreadable header: {err}", path=csv_path, line=1) from None
        if header is None:
            raise DataError("empty ground-truth file", path=csv_path)
        fields = [c.strip() for c in header]
        missing = [c for c in REQUIRED if c not in fields]
        if missing:
            raise DataError(f"header lacks column(s) {', '.join(missing)}", path=csv_path, line=1)
        reader.fieldnames = fields
        while True:
            try:
                row = next(reader)
            except StopIteration:
                break
            except UnicodeDecodeError as err:
                problems.append(
                    DataError(
                        f"not UTF-8 text: {err.reason}; the rest of the file is ignored", path=csv_path, line=reader.line_num + 1
                    )
                )
                break
            except csv.Error as err:  # e.g. a field over csv's size limit: that row only
                problems.append(DataError(f"unreadable row: {err}", path=csv_path, line=reader.line_num))
                continue
            surplus = row.pop(None, None)  # csv.DictReader puts the cells past the header under None
            if surplus:
                # the cells were dropped unread: an unquoted decimal comma (12,5) made a displacement of 12
                problems.append(
                    DataError(
                        f"{len(fields) + len(surplus)} values, the header has {len(fields)} columns "
                        "(quote a value holding a comma; a decimal point, not a comma): row left out",
                        path=csv_path,
                        line=reader.line_num,
                    )
                )
                continue
            try:
                entries.append(_entry(row, reader.line_num, csv_path, root))
            except DataError as err:
                problems.append(err)
    seen: dict[tuple[str, int], int] = {}
    unique: list[Entry] = []
    for e in entries:
        key = (e.traversal, e.position)
        if key in seen:
            problems.append(
                DataError(
                    f"traversal {e.traversal} position {e.position} already given on line {seen[key]}", path=csv_path, line=e.line
                )
            )
            continue
        seen[key] = e.line
        unique.append(e)
    return unique, problems


def load(
    path: Path,
    protocol: str = "reference",
    reference: str | None = None,
    include_uncertain: bool = False,
    name: str | None = None,
) -> Dataset:
    path = Path(path)
    csv_path = _csv_path(path)
    root = csv_path.parent
    if not csv_path.is_file():
        raise DataError(f"{MARKER} not found", path=csv_path)
    if protocol not in ("reference", "first-session"):
        raise ConfigError(f"consolidated protocol must be 'reference', not {protocol!r}")
    entries, problems = read_entries(csv_path, root)
    traversals = sorted({e.traversal for e in entries})
    if not traversals:
        raise DataError("no usable rows", path=csv_path)
    ref = reference or traversals[0]
    if ref not in traversals:
        raise ConfigError(f"reference traversal {ref!r} not among {traversals[:10]}{'...' if len(traversals) > 10 else ''}")
    by_key = {(e.traversal, e.position): e for e in entries}
    pairs: list[Pair] = []
    for e in sorted(entries, key=lambda e: (e.traversal, e.position)):
        if e.traversal == ref:
            continue
        base = by_key.get((ref, e.position))
        if base is None:
            problems.append(
                DataError(f"position {e.position} has no image in reference traversal {ref}", path=csv_path, line=e.line)
            )
            continue
        uncertain = e.uncertain or base.uncertain
        if uncertain and not include_uncertain:
            continue
        pairs.append(
            Pair(
                id=f"{ref}-{e.traversal}/{e.position:03d}",
                map_image=ImageRef(base.image),
                live_image=ImageRef(e.image),
                gt_shift=None if e.displacement is None or base.displacement is None else e.displacement - base.displacement,
                condition=e.condition,
                sequence=e.traversal,
                position=e.position,
                tags=("uncertain",) if uncertain else (),
            )
        )
    return Dataset(
        name=name or (root.name if path.is_dir() else csv_path.stem),
        root=root,
        pairs=pairs,
        loader="consolidated",
        options={"protocol": "reference", "reference": ref, "include_uncertain": include_uncertain},
        problems=problems,
    )


LOADERS.register(
    "consolidated",
    (detect, load),
    doc="thesis layout: consolidated.csv (traversal, position, displacement, condition, uncertain) "
    "+ images/<traversal>/<position>",
)
