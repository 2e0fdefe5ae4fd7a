"""The Dataset type: a named list of pairs plus the problems found while reading it."""

from __future__ import annotations

import hashlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tralign.errors import DataError
from tralign.types import Pair


@dataclass
class Dataset:
    """Pairs of one data set. Images are not read until a pair is loaded.

    ``problems`` lists input errors that did not stop the loader (a malformed
    ground-truth line affects only its pairs, which are left out and reported here).
    """

    name: str
    root: Path
    pairs: list[Pair]
    loader: str = ""
    options: dict[str, object] = field(default_factory=dict)
    problems: list[DataError] = field(default_factory=list)
    color: bool = False

    def __iter__(self) -> Iterator[Pair]:
        return iter(self.pairs)

    def __len__(self) -> int:
        return len(self.pairs)

    def checksum(self) -> str:
        """SHA-256 over the ground truth and the bytes of every image file the pairs use."""
        digest = hashlib.sha256()
        paths: set[Path] = set()
        for pair in self.pairs:
            digest.update(f"{pair.id}|{pair.gt_shift}|{pair.condition}|{pair.map_image.key}|{pair.live_image.key}\n".encode())
            paths.update((pair.map_image.path, pair.live_image.path))
        for path in sorted(paths):
            try:
                digest.update(Path(path).read_bytes())
            except OSError:
                digest.update(f"missing:{path}".encode())
        return digest.hexdigest()


def read_number_rows(path: Path, min_columns: int, max_columns: int | None = None) -> tuple[list[list[float]], list[DataError]]:
    """Whitespace-separated numeric rows; each bad row becomes a DataError with its line.

    Rows with fewer than ``min_columns`` values or a non-numeric value are bad (returned
    as ``[]`` in their place so row numbers stay aligned); rows with more than
    ``max_columns`` values keep the first ``max_columns`` and are reported as a warning.
    """
    if not path.is_file():
        raise DataError("ground-truth file not found", path=path)
    rows: list[list[float]] = []
    problems: list[DataError] = []
    for number, text in enumerate(path.read_text().splitlines(), start=1):
        fields = text.replace(",", " ").split()
        if not fields:
            continue
        try:
            values = [float(v) for v in fields]
        except ValueError:
            bad = next(v for v in fields if not _is_number(v))
            problems.append(DataError(f"non-numeric value {bad!r}", path=path, line=number))
            rows.append([])
            continue
        if len(values) < min_columns:
            problems.append(DataError(f"expected {min_columns} values, found {len(values)}", path=path, line=number))
            rows.append([])
            continue
        if max_columns is not None and len(values) > max_columns:
            problems.append(
                DataError(f"warning: {len(values)} values, using the first {max_columns}", path=path, line=number)
            )
            values = values[:max_columns]
        rows.append(values)
    return rows, problems


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False
