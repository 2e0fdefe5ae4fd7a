"""A manifest file listing pairs: the way to bring your own data.

CSV (header row required) or YAML (a list of mappings, or ``{pairs: [...]}``) with fields

=========  ===========================================================================
map        map image path, relative to the manifest's folder (required)
live       live image path, relative to the manifest's folder (required)
gt         ground-truth shift ``x_live - x_map`` in px; empty = unknown
condition  e.g. ``day``, ``transition``, ``night`` (default ``all``)
sequence   traversal/session id of the live image
position   place index along the path (integer)
tags       ``;``-separated flags, e.g. ``uncertain`` (annotator not confident)
id         pair id (default ``row<N>``)
=========  ===========================================================================

A folder holding ``pairs.csv`` (or ``pairs.yaml`` / ``pairs.yml``) is read as that manifest, whatever
other layout it also has.
Paths may not leave the manifest's folder (or the ``root`` given). Pairs tagged
``uncertain`` are left out unless ``include_uncertain=True``, as the thesis did.
A bad row is reported with the manifest's path and line and left out; the others load.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

from tralign.datasets import LOADERS
from tralign.datasets.base import Dataset, check_position, finite_number, is_utf8, load_yaml
from tralign.errors import DataError
from tralign.files import is_file, open_text, resolve_path
from tralign.types import ImageRef, Pair

SUFFIXES = (".csv", ".yaml", ".yml")
REQUIRED = ("map", "live")


#: the manifest a folder may hold: ``tralign evaluate mydata`` reads ``mydata/pairs.csv``
FOLDER_MANIFESTS = tuple(f"pairs{suffix}" for suffix in SUFFIXES)


def detect(path: Path) -> bool:
    if path.is_dir():
        return any((path / name).is_file() for name in FOLDER_MANIFESTS)
    return path.is_file() and path.suffix.lower() in SUFFIXES


def _folder_manifest(folder: Path) -> Path:
    found = [folder / name for name in FOLDER_MANIFESTS if (folder / name).is_file()]
    if len(found) != 1:
        listing = " and ".join(p.name for p in found) or "no " + " or ".join(FOLDER_MANIFESTS)
        raise DataError(f"a manifest folder needs exactly one of {', '.join(FOLDER_MANIFESTS)}; found {listing}", path=folder)
    return found[0]


Row = tuple[int, "dict[str, Any] | DataError"]


def _rows(path: Path) -> Iterator[Row]:
    """``(line, row)`` per entry; an entry that cannot be read is a DataError in its place."""
    if path.suffix.lower() == ".csv":
        return _csv_rows(path, _open_csv(path))
    data = load_yaml(path)
    if isinstance(data, dict):
        data = data.get("pairs", [])
    if not isinstance(data, list):
        raise DataError("YAML manifest must be a list of pairs or {pairs: [...]}", path=path)
    return iter([(i + 1, row) for i, row in enumerate(data)])


def _open_csv(path: Path) -> tuple[TextIO, Any, list[str]]:
    """The open file, its reader past the header, and the header (checked)."""
    # utf-8-sig: a byte-order mark (Excel writes one) must not become part of the first column's name;
    # a FIFO or a device is refused, not read (open_text)
    f = open_text(path, what="manifest")
    reader = csv.reader(f)
    try:
        header = [c.strip() for c in next(reader)]
    except StopIteration:
        f.close()
        raise DataError("empty manifest", path=path) from None
    except (csv.Error, UnicodeDecodeError) as err:
        f.close()
        raise DataError(f"unreadable header: {err}", path=path, line=1) from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        f.close()
        raise DataError(f"header lacks column(s) {', '.join(missing)}", path=path, line=1)
    return f, reader, header


def _csv_rows(path: Path, opened: tuple[TextIO, Any, list[str]]) -> Iterator[Row]:
    # a generator: a million-row manifest is never held as a million dicts
    f, reader, header = opened
    with f:
        while True:
            try:
                fields = next(reader)
            except StopIteration:
                return
            except UnicodeDecodeError as err:
                yield (
                    reader.line_num + 1,
                    DataError(f"not UTF-8 text: {err.reason}; the rest is ignored", path=path, line=reader.line_num + 1),
                )
                return  # the decoder cannot resynchronise
            except csv.Error as err:  # e.g. a field over csv's size limit: that row only
                yield reader.line_num, DataError(f"unreadable row: {err}", path=path, line=reader.line_num)
                continue
            if not fields:
                continue
            if len(fields) != len(header):
                yield (
                    reader.line_num,
                    DataError(f"{len(fields)} columns, header has {len(header)}", path=path, line=reader.line_num),
                )
                continue
            yield reader.line_num, dict(zip(header, fields, strict=False))


class _Resolver:
    """Image references from paths relative to the data-set root, each path checked once
    (big manifests name the same map image on many rows)."""

    def __init__(self, root: Path):
        self.root = root
        self.resolved_root = root.resolve()
        self.known: dict[str, ImageRef | str] = {}

    def __call__(self, text: str, path: Path, line: int) -> ImageRef:
        found = self.known.get(text)
        if found is None:
            candidate = resolve_path(self.root / text)
            if isinstance(candidate, str):
                found = f"image path {text!r} cannot be resolved: {candidate}"
            elif not candidate.is_relative_to(self.resolved_root):
                found = f"path {text!r} leaves the data-set root {self.root}"
            elif isinstance(exists := is_file(candidate), str):
                found = f"image path {text!r} cannot be read: {exists}"
            elif not exists:
                found = f"image {text!r} not found"
            else:
                found = ImageRef(candidate)  # frozen: one instance can serve every row
            self.known[text] = found
        if isinstance(found, str):
            raise DataError(found, path=path, line=line)
        return found


SCALARS = (str, int, float)
TEXT_FIELDS = ("map", "live", "id", "condition", "sequence")


def _text(row: dict[str, Any], column: str, path: Path, line: int) -> str:
    value = row.get(column)
    if type(value) is str:
        return value.strip()
    if value is None:
        return ""
    if not isinstance(value, SCALARS) or isinstance(value, bool):
        raise DataError(f"{column!r} must be text, not {type(value).__name__} {str(value)[:40]!r}", path=path, line=line)
    return str(value).strip()


def _tags(value: Any, path: Path, line: int) -> tuple[str, ...]:
    if value is None or value == "":
        return ()
    items = value if isinstance(value, list) else str(value).split(";") if isinstance(value, SCALARS) else None
    if items is None or not all(isinstance(t, SCALARS) and not isinstance(t, bool) for t in items):
        raise DataError(f"tags must be text (';'-separated) or a list of words, not {str(value)[:40]!r}", path=path, line=line)
    return tuple(str(t).strip() for t in items if str(t).strip())


def _pair(row: Any, line: int, path: Path, resolve: _Resolver, where: str) -> Pair:
    if not isinstance(row, dict):
        raise DataError(f"{where} is not a mapping", path=path, line=line)
    texts = {}
    for column in TEXT_FIELDS:
        value = row.get(column)
        texts[column] = value.strip() if type(value) is str else _text(row, column, path, line)
    for column in REQUIRED:
        if not texts[column]:
            raise DataError(f"empty {column!r}", path=path, line=line)
    for column, text in texts.items():  # a YAML "\udc80" escape: no result could store it
        if not is_utf8(text):
            raise DataError(f"{column!r} {ascii(text)[:60]} is not UTF-8 text", path=path, line=line)
    gt_value = row.get("gt")
    gt = None if gt_value is None or gt_value == "" else finite_number(gt_value, "gt", path, line)
    position_value = row.get("position")
    try:
        position = None if position_value is None or position_value == "" else _integer(position_value)
    except (TypeError, ValueError, OverflowError):
        raise DataError(f"position {position_value!r} is not an integer", path=path, line=line) from None
    if position is not None:
        check_position(position, path, line)
    return Pair(
        id=texts["id"] or f"row{line}",
        map_image=resolve(texts["map"], path, line),
        live_image=resolve(texts["live"], path, line),
        gt_shift=gt,
        condition=texts["condition"] or "all",
        sequence=texts["sequence"],
        position=position,
        tags=_tags(row.get("tags"), path, line),
    )


def _integer(value: Any) -> int:
    if type(value) is str:
        return int(value)
    if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
        raise ValueError(value)
    return int(value)


def load(path: Path, include_uncertain: bool = False, root: str | Path | None = None, name: str | None = None) -> Dataset:
    """The pairs of manifest ``path``, or of ``path/pairs.csv`` (``.yaml``, ``.yml``) for a folder,
    which then names the data set."""
    path = Path(path)
    if path.is_dir():
        name = name or path.name
        path = _folder_manifest(path)
    base = Path(root) if root is not None else path.parent
    resolve = _Resolver(base)
    where = "row" if path.suffix.lower() == ".csv" else "entry"
    pairs: list[Pair] = []
    problems: list[DataError] = []
    first_line: dict[str, int] = {}
    duplicates: dict[str, list[int]] = {}
    for line, row in _rows(path):
        try:
            if isinstance(row, DataError):
                raise row
            pair = _pair(row, line, path, resolve, where)
        except DataError as err:
            problems.append(err)
            continue
        if "uncertain" in pair.tags and not include_uncertain:
            continue
        if pair.id in first_line:  # one dict look-up per row: linear in the manifest's length
            duplicates.setdefault(pair.id, [first_line[pair.id]]).append(line)
        else:
            first_line[pair.id] = line
        pairs.append(pair)
    if duplicates:
        listing = "; ".join(f"{i!r} on lines {', '.join(map(str, found[:5]))}" for i, found in list(duplicates.items())[:5])
        raise DataError(f"{len(duplicates)} duplicate pair id(s): {listing}", path=path)
    return Dataset(
        name=name or path.stem,
        root=base,
        pairs=pairs,
        loader="manifest",
        options={"include_uncertain": include_uncertain},
        problems=problems,
        source=path,
    )


LOADERS.register("manifest", (detect, load), doc="CSV/YAML list of map, live, gt, condition, sequence, position, tags")
