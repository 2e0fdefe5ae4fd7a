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

Paths may not leave the manifest's folder (or the ``root`` given). Pairs tagged
``uncertain`` are left out unless ``include_uncertain=True``, as the thesis did.
A bad row is reported with the manifest's path and line and left out; the others load.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from tralign.datasets.base import Dataset
from tralign.errors import DataError
from tralign.registry import LOADERS
from tralign.types import ImageRef, Pair

SUFFIXES = (".csv", ".yaml", ".yml")
REQUIRED = ("map", "live")


def detect(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in SUFFIXES


def _rows(path: Path) -> list[tuple[int, dict[str, Any]]]:
    if path.suffix.lower() == ".csv":
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None:
                raise DataError("empty manifest", path=path)
            missing = [c for c in REQUIRED if c not in reader.fieldnames]
            if missing:
                raise DataError(f"header lacks column(s) {', '.join(missing)}", path=path, line=1)
            rows = []
            for row in reader:
                if None in row:
                    raise DataError(f"{len(reader.fieldnames) + len(row[None])} columns, header has {len(reader.fieldnames)}", path=path, line=reader.line_num)
                rows.append((reader.line_num, row))
            return rows
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise DataError(f"invalid YAML: {err}", path=path, line=mark.line + 1 if mark else None) from None
    if isinstance(data, dict):
        data = data.get("pairs", [])
    if not isinstance(data, list):
        raise DataError("YAML manifest must be a list of pairs or {pairs: [...]}", path=path)
    return [(i + 1, row) for i, row in enumerate(data)]


def _resolve(root: Path, text: str, path: Path, line: int) -> Path:
    candidate = (root / str(text)).resolve()
    if not candidate.is_relative_to(root.resolve()):
        raise DataError(f"path {text!r} leaves the data-set root {root}", path=path, line=line)
    if not candidate.is_file():
        raise DataError(f"image {text!r} not found", path=path, line=line)
    return candidate


def load(path: Path, include_uncertain: bool = False, root: str | Path | None = None, name: str | None = None) -> Dataset:
    path = Path(path)
    base = Path(root) if root is not None else path.parent
    pairs: list[Pair] = []
    problems: list[DataError] = []
    for line, row in _rows(path):
        where = "row" if path.suffix.lower() == ".csv" else "entry"
        try:
            if not isinstance(row, dict):
                raise DataError(f"{where} is not a mapping", path=path, line=line)
            for column in REQUIRED:
                if not row.get(column):
                    raise DataError(f"empty {column!r}", path=path, line=line)
            gt_text = row.get("gt")
            try:
                gt = None if gt_text in (None, "") else float(gt_text)
            except (TypeError, ValueError):
                raise DataError(f"gt {gt_text!r} is not a number", path=path, line=line) from None
            position_text = row.get("position")
            try:
                position = None if position_text in (None, "") else int(position_text)
            except (TypeError, ValueError):
                raise DataError(f"position {position_text!r} is not an integer", path=path, line=line) from None
            tags_value = row.get("tags") or ""
            tags = tuple(tags_value) if isinstance(tags_value, list) else tuple(t.strip() for t in str(tags_value).split(";") if t.strip())
            map_path = _resolve(base, row["map"], path, line)
            live_path = _resolve(base, row["live"], path, line)
        except DataError as err:
            problems.append(err)
            continue
        if "uncertain" in tags and not include_uncertain:
            continue
        pairs.append(
            Pair(
                id=str(row.get("id") or f"row{line}"),
                map_image=ImageRef(map_path),
                live_image=ImageRef(live_path),
                gt_shift=gt,
                condition=str(row.get("condition") or "all"),
                sequence=str(row.get("sequence") or ""),
                position=position,
                tags=tags,
            )
        )
    ids = [p.id for p in pairs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise DataError(f"duplicate pair id(s): {', '.join(dup[:5])}", path=path)
    return Dataset(
        name=name or path.stem,
        root=base,
        pairs=pairs,
        loader="manifest",
        options={"include_uncertain": include_uncertain},
        problems=problems,
    )


LOADERS.register("manifest", (detect, load), doc="CSV/YAML list of map, live, gt, condition, sequence, position, tags")
