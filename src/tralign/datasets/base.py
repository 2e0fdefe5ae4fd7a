"""The Dataset type: a named list of pairs plus the problems found while reading it."""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from tralign.errors import DataError
from tralign.files import file_sha256
from tralign.files import read_text as _read_text
from tralign.types import Pair


@dataclass
class Dataset:
    """Pairs of one data set. Images are not read until a pair is loaded.

    ``pairs`` is usually a list; a generated data set may make each pair when it is asked for
    (:class:`~tralign.datasets.synthetic.KnownShiftPairs`), which tralign's runner supports by
    taking pairs by index.

    ``problems`` lists input errors that did not stop the loader (a malformed
    ground-truth line affects only its pairs, which are left out and reported here).
    """

    name: str
    root: Path
    pairs: Sequence[Pair]
    loader: str = ""
    options: dict[str, object] = field(default_factory=dict)
    problems: list[DataError] = field(default_factory=list)
    color: bool = False
    #: an evaluation track beyond single pairs (:mod:`tralign.datasets.tracks`); None: single pairs
    track: Any = None
    #: the path it was opened from (a manifest file, or the folder given); ``root`` is the folder image paths start from
    source: Path | None = None

    def __iter__(self) -> Iterator[Pair]:
        return iter(self.pairs)

    def __len__(self) -> int:
        return len(self.pairs)

    def __repr__(self) -> str:
        # The generated repr listed every pair: 30 MB for 100,000 pairs, a notebook's output flooded
        # (a generated data set made every pair to print it). The pairs are in ``pairs``.
        track = "" if self.track is None else f", track={self.track!r}"
        return (
            f"Dataset(name={self.name!r}, loader={self.loader!r}, pairs={len(self.pairs)}, root={str(self.root)!r}, "
            f"options={self.options!r}, problems={len(self.problems)}, color={self.color}{track})"
        )

    def duplicate_ids(self) -> list[str]:
        """Pair ids used more than once (results are stored by id, so they would overwrite)."""
        return sorted(i for i, n in Counter(p.id for p in self.pairs).items() if n > 1)

    def checksum(self, file_sums: dict[str, str] | None = None) -> str:
        """SHA-256 over the ground truth and the content of every image file the pairs use.

        Files are hashed one at a time and streamed (:func:`~tralign.files.file_sha256`): a FIFO,
        a device or an oversized file is never read, only marked. ``file_sums``: the result of
        :meth:`file_checksums`, when the caller already has it.
        """
        sums = self.file_checksums() if file_sums is None else file_sums
        digest = hashlib.sha256()
        paths: set[str] = set()
        for pair in self.pairs:
            digest.update(f"{pair.id}|{pair.gt_shift}|{pair.condition}|{pair.map_image.key}|{pair.live_image.key}\n".encode())
            paths.update((str(pair.map_image.path), str(pair.live_image.path)))
        for path in sorted(paths):
            digest.update(f"{path}:{sums.get(path) or file_sha256(path)}\n".encode())
        return digest.hexdigest()

    def file_checksums(self) -> dict[str, str]:
        """SHA-256 of each image file the pairs use, by path (see :func:`~tralign.files.file_sha256`)."""
        paths = {str(ref.path) for pair in self.pairs for ref in (pair.map_image, pair.live_image)}
        return {path: file_sha256(path) for path in sorted(paths)}


def is_utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate: a file name's bytes that are not UTF-8, or a "\\udc80" escape
        return False
    return True


def leave_out_unencodable(ds: Dataset, source: Path) -> Dataset:
    """``ds`` without the pairs whose id, labels or image paths are not UTF-8 text, each
    reported in ``problems``; a DataError naming ``source`` when its name or folder is not.

    Every result row stores them as text (the Parquet parts, the checksum of the pairs): a file
    named in another encoding (Latin-1 from an old disk) or a YAML ``"\\udc80"`` escape was a
    traceback, and at a results flush it lost the rows computed since the last one.
    """
    if not is_utf8(ds.name) or not is_utf8(str(ds.root)):
        raise DataError(
            "the data set's folder or name is not UTF-8 text (a name written in another encoding); rename it", path=source
        )

    def fields(pair: Pair) -> list[tuple[str, str]]:
        return [
            ("id", pair.id),
            ("condition", pair.condition),
            ("sequence", pair.sequence),
            ("tags", ";".join(pair.tags)),
            ("map image path", str(pair.map_image.path)),
            ("live image path", str(pair.live_image.path)),
        ]

    bad = [i for i, pair in enumerate(ds.pairs) if not is_utf8("|".join(v for _, v in fields(pair)))]
    if not bad:
        return ds
    for i in bad:
        pair = ds.pairs[i]
        what = next(name for name, value in fields(pair) if not is_utf8(value))
        shown = ascii(pair.id) if what != "id" else f"number {i + 1}"
        ds.problems.append(DataError(f"pair {shown}: its {what} is not UTF-8 text; rename it: pair left out", path=source))
    left_out = set(bad)
    ds.pairs = [pair for i, pair in enumerate(ds.pairs) if i not in left_out]
    return ds


def check_unique_ids(datasets: list[Dataset]) -> None:
    """Refuse a data set whose pair ids repeat: results are stored per id, so one pair's
    result would silently replace another's."""
    for ds in datasets:
        duplicates = ds.duplicate_ids()
        if duplicates:
            shown = ", ".join(repr(i) for i in duplicates[:5]) + (" ..." if len(duplicates) > 5 else "")
            raise DataError(f"data set {ds.name!r} uses {len(duplicates)} pair id(s) more than once: {shown}", path=ds.root)


def read_number_rows(path: Path, min_columns: int, max_columns: int | None = None) -> tuple[list[list[float]], list[DataError]]:
    """Whitespace-separated numeric rows; each bad row becomes a DataError with its line.

    Rows with fewer than ``min_columns`` values or a non-numeric value are bad (returned
    as ``[]`` in their place so row numbers stay aligned); rows with more than
    ``max_columns`` values keep the first ``max_columns`` and are reported as a warning.
    """
    if not path.exists():
        raise DataError("ground-truth file not found", path=path)
    rows: list[list[float]] = []
    problems: list[DataError] = []
    for number, text in enumerate(read_text(path).splitlines(), start=1):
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
        if not all(math.isfinite(v) for v in values):
            bad = next(v for v in fields if not math.isfinite(float(v)))
            problems.append(DataError(f"non-finite value {bad!r}", path=path, line=number))
            rows.append([])
            continue
        if len(values) < min_columns:
            problems.append(DataError(f"expected {min_columns} values, found {len(values)}", path=path, line=number))
            rows.append([])
            continue
        if max_columns is not None and len(values) > max_columns:
            problems.append(DataError(f"warning: {len(values)} values, using the first {max_columns}", path=path, line=number))
            values = values[:max_columns]
        rows.append(values)
    return rows, problems


def read_text(path: Path) -> str:
    """A text file as UTF-8 without its byte-order mark, or a DataError naming it; a FIFO, a
    device or a file over :data:`~tralign.files.MAX_TEXT_BYTES` is refused unread."""
    return _read_text(path)


def finite_number(value: object, what: str, path: Path, line: int | None) -> float | None:
    """``value`` as a finite float (None for empty), or a DataError naming the field and line.

    NaN and infinities are refused: they pass every comparison silently and would turn
    statistics into inf or NaN (and JSON output into ``Infinity``, which is not JSON).
    """
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    if isinstance(value, bool):
        raise DataError(f"{what} {value!r} is not a number", path=path, line=line)
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise DataError(f"{what} {value!r} is not a number", path=path, line=line) from None
    if not math.isfinite(number):
        raise DataError(f"{what} {value!r} is not a finite number", path=path, line=line)
    return number


#: the largest place index a pair may have: results store it as a 64-bit integer, and a larger
#: one made writing the run's results fail, losing every row computed since the last write
MAX_POSITION = 2**63 - 1


def check_position(position: int, path: Path, line: int | None) -> int:
    """``position`` unless it is beyond what a result can store (a DataError naming the line)."""
    if abs(position) > MAX_POSITION:
        raise DataError(f"position {position} is too large for a place index (at most {MAX_POSITION})", path=path, line=line)
    return position


#: nodes a YAML file may expand to through aliases, beyond the nodes written in it
YAML_ALIAS_BUDGET = 100_000


def load_yaml(path: Path) -> object:
    """Parse a YAML file safely: plain data only, and no alias bombs (see :func:`parse_yaml`)."""
    return parse_yaml(read_text(path), path)


def parse_yaml(text: str, path: str | Path) -> object:
    """Parse YAML ``text`` (read from ``path``, named in errors) safely: plain data only, and
    no alias bombs.

    Aliases let a few hundred bytes stand for billions of nodes ("billion laughs");
    ``safe_load`` builds them as shared references, but anything that walks the data then
    hangs. The expanded size is counted on the node graph before anything is built.
    """
    import yaml

    path = Path(path)
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is not None:
            written, expanded = _yaml_sizes(node)
            if expanded > written + YAML_ALIAS_BUDGET:
                raise DataError(
                    f"YAML aliases expand {written} nodes to {expanded} (more than {YAML_ALIAS_BUDGET} extra): refused", path=path
                )
        return loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        problem = getattr(err, "problem", None) or err
        raise DataError(f"invalid YAML ({problem})", path=path, line=mark.line + 1 if mark else None) from None
    except RecursionError:
        raise DataError("YAML nests too deeply", path=path) from None
    finally:
        loader.dispose()


def _yaml_sizes(root: object) -> tuple[int, int]:
    """(distinct nodes, nodes after expanding every alias) of a composed YAML node graph;
    a recursive alias counts as infinitely many."""
    infinite = 1 << 62
    expanded: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[object, bool]] = [(root, False)]
    while stack:  # iterative post-order: deep nesting must not hit Python's recursion limit
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            active.discard(key)
            expanded[key] = min(infinite, 1 + sum(expanded[id(c)] for c in _yaml_children(node)))
            continue
        if key in expanded:
            continue
        if key in active:  # an alias inside its own anchor
            return len(expanded), infinite
        active.add(key)
        stack.append((node, True))
        stack.extend((child, False) for child in _yaml_children(node) if id(child) not in expanded)
    return len(expanded), expanded[id(root)]


def _yaml_children(node: object) -> list[object]:
    import yaml

    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [item for pair in node.value for item in pair]
    return []


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def with_image_bits(dataset: Dataset, bits: int) -> Dataset:
    """``dataset`` with every image read with ``bits`` significant bits of a 16-bit file (12: a 12-bit camera's
    0..4095 in a 16-bit PNG or TIFF; 16, the default, keeps the top byte and returns ``dataset`` itself).
    8-bit files are read alike whatever ``bits`` (:func:`tralign.images.io.load_image`)."""
    from tralign.images.io import check_image_bits

    if check_image_bits(bits) == 16:
        return dataset
    pairs = [
        replace(p, map_image=replace(p.map_image, bits=bits), live_image=replace(p.live_image, bits=bits)) for p in dataset.pairs
    ]
    return replace(dataset, pairs=pairs, options={**dataset.options, "image_bits": bits})
