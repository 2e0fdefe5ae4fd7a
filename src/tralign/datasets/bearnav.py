"""BearNav (stroll_bearnav) map folders.

What stroll_bearnav writes, as read from its source (``src/mapper.cpp`` and
``src/mapPreprocessor.cpp`` of gestom/stroll_bearnav; not copied, re-implemented here):

* one OpenCV FileStorage YAML file per map position, ``<prefix>_<distance>.yaml`` with the
  travelled distance in metres printed ``%.3f`` (the older ``loadMap`` node used
  ``<distance>.yaml`` without a prefix). Nodes: ``Keypoints`` (``write(fs, vector<KeyPoint>)``:
  7 numbers per keypoint ``x, y, size, angle, response, octave, class_id``, flat in OpenCV 2/3,
  one flow sequence per keypoint in OpenCV 4), ``Descriptors`` (a matrix, one row per
  keypoint; the mapper stores them as ``CV_32F`` whatever the descriptor) and, in most maps,
  ``Image`` (the BGR8 camera image; some mappers skip it);
* ``<prefix>.yaml`` with a ``Path`` node: the path profile, 4 floats per speed change
  ``distance, forward, angular, flipper`` (read by ``read_path_profile``, not needed to align).

The map preprocessor picks, for the current distance, the map position with the nearest
distance; pairs here are formed the same way. A data set is a folder with several maps
(prefixes), one per traversal: the ``reference`` prefix (default: the first in sorted order)
is the map, every other prefix is a live traversal.

Ground truth: stroll_bearnav's source does not define a ground-truth file; this reader
accepts, next to the maps, ``<prefix>_gt.txt`` (or ``<prefix>.txt``) with one line
``offX offY`` per map position of that prefix, in increasing distance order, giving the
image's offset in px relative to a common reference (like GRIEF's displacements.txt). Then
``gt = offX_live - offX_map`` (tralign's ``x_live - x_map``). Without the files, gt is empty.

What was verified: tests write maps with ``cv2.FileStorage`` in both keypoint encodings and
read them back; no map recorded by a real robot was available here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from tralign.datasets import LOADERS
from tralign.datasets.base import Dataset, read_number_rows
from tralign.errors import ConfigError, DataError
from tralign.images import check_filestorage
from tralign.types import ImageRef, Pair

if TYPE_CHECKING:
    import cv2
    import numpy as np

MAP_FILE = re.compile(r"^(?:(?P<prefix>.*)_)?(?P<distance>-?\d+(?:\.\d+)?)\.ya?ml$")
KEYPOINT_FIELDS = 7


@dataclass
class BearnavMap:
    """One map position: where it was taken and what it holds."""

    path: Path
    prefix: str
    distance: float
    has_image: bool
    keypoints: list[cv2.KeyPoint] = field(default_factory=list)
    descriptors: np.ndarray | None = None


def _parse_name(path: Path) -> tuple[str, float] | None:
    m = MAP_FILE.match(path.name)
    if not m:
        return None
    return m.group("prefix") or "", float(m.group("distance"))


def _read_keypoints(node: cv2.FileNode, path: Path) -> list[cv2.KeyPoint]:
    import cv2  # on use, here and below: discovering the loaders (the CLI's --loader choices) imports no OpenCV

    if node.isNone() or node.empty():
        return []
    if not node.isSeq():
        raise DataError("'Keypoints' is not a sequence", path=path)
    first = node.at(0)
    if first.isSeq():  # OpenCV 4: one sequence per keypoint
        rows = [[node.at(i).at(j).real() for j in range(node.at(i).size())] for i in range(node.size())]
    else:  # OpenCV 2/3: one flat sequence
        flat = [node.at(i).real() for i in range(node.size())]
        if len(flat) % KEYPOINT_FIELDS:
            raise DataError(f"'Keypoints' has {len(flat)} numbers, not a multiple of {KEYPOINT_FIELDS}", path=path)
        rows = [flat[i : i + KEYPOINT_FIELDS] for i in range(0, len(flat), KEYPOINT_FIELDS)]
    keypoints = []
    for row in rows:
        if len(row) < KEYPOINT_FIELDS:
            raise DataError(f"a keypoint has {len(row)} numbers, expected {KEYPOINT_FIELDS}", path=path)
        x, y, size, angle, response, octave, class_id = row[:KEYPOINT_FIELDS]
        keypoints.append(cv2.KeyPoint(x, y, size, angle, response, int(octave), int(class_id)))
    return keypoints


def read_map(path: str | Path, features: bool = True) -> BearnavMap:
    """Read one ``<prefix>_<distance>.yaml`` map file (keypoints and descriptors unless
    ``features=False``; the image itself is loaded lazily through ``ImageRef``)."""
    import cv2  # on use, as the rest of this module: data-set discovery stays free of OpenCV

    path = Path(path)
    parsed = _parse_name(path)
    if parsed is None:
        raise DataError("not a BearNav map file name (<prefix>_<distance>.yaml)", path=path)
    fs = _open(path)
    try:
        if not fs.isOpened():
            raise DataError("cannot open OpenCV FileStorage YAML", path=path)
        image_node = fs.getNode("Image")
        has_image = not image_node.isNone() and not image_node.empty()
        keypoints: list[cv2.KeyPoint] = []
        descriptors = None
        if features:
            keypoints = _read_keypoints(fs.getNode("Keypoints"), path)
            desc_node = fs.getNode("Descriptors")
            descriptors = None if desc_node.isNone() or desc_node.empty() else desc_node.mat()
            if descriptors is not None and keypoints and descriptors.shape[0] != len(keypoints):
                raise DataError(f"{len(keypoints)} keypoints but {descriptors.shape[0]} descriptor rows", path=path)
        if not has_image and fs.getNode("Keypoints").isNone():
            raise DataError("neither 'Image' nor 'Keypoints' in this map file", path=path)
    except (cv2.error, SystemError) as err:  # a node of another type than a map file's: OpenCV asserts
        raise DataError(f"not a BearNav map file: {str(err).strip().splitlines()[-1]}", path=path) from None
    finally:
        fs.release()
    return BearnavMap(path, parsed[0], parsed[1], has_image, keypoints, descriptors)


def _open(path: Path) -> cv2.FileStorage:
    import cv2

    check_filestorage(path)  # a hostile file would crash OpenCV's parser, and the process with it
    try:
        return cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # the parser's error surfaces as either
        cause = err.__cause__ or err
        detail = getattr(cause, "err", None) or str(cause).splitlines()[-1]
        raise DataError(f"cannot parse OpenCV FileStorage YAML: {detail}", path=path) from None


def read_path_profile(path: str | Path) -> np.ndarray:
    """The ``Path`` node of ``<prefix>.yaml`` as rows ``distance, forward, angular, flipper``."""
    import cv2
    import numpy as np

    path = Path(path)
    fs = _open(path)
    try:
        node = fs.getNode("Path")
        if node.isNone():
            raise DataError("no 'Path' node", path=path)
        # C++ writes vector<float> as a sequence; a matrix is accepted too.
        if node.isSeq():
            items = [node.at(i) for i in range(node.size())]
            # real() of a string item (`nan`, a typo: OpenCV's NaN is `.nan`) is DBL_MAX, which
            # the profile's finite check passes: the repeat would have been sent 1.8e308 m/s
            wrong = [i for i, item in enumerate(items) if not (item.isReal() or item.isInt())]
            if wrong:
                raise DataError(f"'Path' item {wrong[0]} is not a number ({len(wrong)} such item(s))", path=path)
            values = np.array([item.real() for item in items], dtype=float)
        else:
            try:  # mat() of a scalar or of a map that is no opencv-matrix is an OpenCV assertion
                matrix = node.mat() if node.isMap() else None
            except cv2.error:
                matrix = None
            if matrix is None:
                raise DataError("'Path' is neither a sequence nor a matrix of numbers", path=path)
            values = np.asarray(matrix, dtype=float).ravel()
    finally:
        fs.release()
    if values.size % 4:
        raise DataError(f"'Path' has {values.size} numbers, not a multiple of 4", path=path)
    return values.reshape(-1, 4)


def _map_files(path: Path) -> dict[str, list[Path]]:
    named = {p: parsed for p in sorted(path.iterdir()) if p.is_file() and (parsed := _parse_name(p)) is not None}
    prefixes = {prefix for prefix, _ in named.values()}
    groups: dict[str, list[Path]] = {}
    for p, (prefix, _) in named.items():
        # <prefix>.yaml is that prefix's path profile: for a prefix such as run_1 its name reads
        # as a map of prefix 'run' at 1 m (an error in every load, and a ground-truth line taken)
        if p.name.rsplit(".", 1)[0] in prefixes:
            continue
        groups.setdefault(prefix, []).append(p)
    return groups


def _looks_like_filestorage(path: Path) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(5) == b"%YAML"  # OpenCV writes "%YAML:1.0" first
    except OSError:
        return False


def detect(path: Path) -> bool:
    if not path.is_dir():
        return False
    for files in _map_files(path).values():
        return _looks_like_filestorage(files[0])
    return False


def _ground_truth(path: Path, prefix: str, count: int, problems: list[DataError]) -> list[float | None] | None:
    for name in (f"{prefix}_gt.txt", f"{prefix}.txt") if prefix else ("gt.txt",):
        gt_path = path / name
        if gt_path.is_file():
            rows, rp = read_number_rows(gt_path, min_columns=1, max_columns=2)
            problems.extend(rp)
            if len(rows) != count:
                problems.append(DataError(f"{len(rows)} ground-truth lines for {count} maps of prefix {prefix!r}", path=gt_path))
            return [row[0] if row else None for row in rows] + [None] * max(0, count - len(rows))
    return None


def load(path: Path, reference: str | None = None, name: str | None = None) -> Dataset:
    import numpy as np

    path = Path(path)
    groups = _map_files(path)
    if not groups:
        raise DataError("no <prefix>_<distance>.yaml map files", path=path)
    problems: list[DataError] = []
    maps: dict[str, list[BearnavMap]] = {}
    # each readable map's place among all map files of its prefix, in distance order: the line of
    # its ground truth. An unreadable file keeps its line, or every later map would take the
    # ground truth of the one before it.
    ranks: dict[str, list[int]] = {}
    counts: dict[str, int] = {}
    for prefix, files in groups.items():
        read: list[BearnavMap] = []
        ranks[prefix] = []
        ordered = sorted(files, key=lambda f: (_parse_name(f) or ("", 0.0))[1])  # every file here has a map name
        for rank, f in enumerate(ordered):
            try:
                read.append(read_map(f, features=False))
                ranks[prefix].append(rank)
            except DataError as err:
                problems.append(err)
        maps[prefix], counts[prefix] = read, len(ordered)
    prefixes = sorted(p for p in maps if maps[p])
    if not prefixes:
        raise DataError("no readable map files", path=path)
    ref = reference if reference is not None else prefixes[0]
    if ref not in prefixes:
        raise ConfigError(f"reference map prefix {ref!r} not among {prefixes}")
    gts = {p: _ground_truth(path, p, counts[p], problems) for p in prefixes}
    ref_maps = maps[ref]
    ref_distances = np.array([m.distance for m in ref_maps])
    pairs: list[Pair] = []
    for prefix in prefixes:
        if prefix == ref:
            continue
        labels: dict[str, Path] = {}
        for live, j in zip(maps[prefix], ranks[prefix], strict=True):
            # The id carries the distance as written in the file name, not rounded: maps at
            # 1.0001 and 1.0004 m are two pairs and must not overwrite each other's results.
            named = MAP_FILE.match(live.path.name)
            assert named is not None  # the maps were chosen by this pattern (_map_files)
            label = named.group("distance")
            if label in labels:
                problems.append(DataError(f"same distance as {labels[label].name}: left out", path=live.path))
                continue
            labels[label] = live.path
            i = int(np.argmin(np.abs(ref_distances - live.distance)))
            base = ref_maps[i]
            missing = [m.path.name for m in (base, live) if not m.has_image]
            if missing:
                problems.append(DataError(f"map(s) {', '.join(missing)} hold keypoints only, no image: pair left out", path=path))
                continue
            gt = None
            ref_gt, live_gt = gts[ref], gts[prefix]
            if ref_gt is not None and live_gt is not None:
                at_ref, at_live = ref_gt[ranks[ref][i]], live_gt[j]
                if at_ref is not None and at_live is not None:
                    gt = at_live - at_ref
            pairs.append(
                Pair(
                    id=f"{ref or 'map'}-{prefix}/{label}",
                    map_image=ImageRef(base.path),
                    live_image=ImageRef(live.path),
                    gt_shift=gt,
                    condition=prefix,
                    sequence=prefix,
                    position=j,
                )
            )
    return Dataset(
        name=name or path.name, root=path, pairs=pairs, loader="bearnav", options={"reference": ref}, problems=problems
    )


LOADERS.register(
    "bearnav", (detect, load), doc="stroll_bearnav map folder: <prefix>_<distance>.yaml (Image, Keypoints, Descriptors)"
)
