"""GRIEF's season-folder layout (e.g. Stromovka).

::

    ROOT/season_00/000000000.jpg ...   one image per place, %09d = place index
    ROOT/season_00/displacements.txt   line i: "dx dy" of image i relative to a common reference
    ROOT/season_01/...

The ground truth of a pair is ``gt = dx_live - dx_map`` (tralign's ``x_live - x_map``).
Protocols: ``reference`` (default: every season against ``reference``, the first season
unless named) and ``all-pairs`` (every season pair a < b, a as map).
"""

from __future__ import annotations

import re
from itertools import combinations
from pathlib import Path

from tralign.datasets import LOADERS
from tralign.datasets.base import Dataset, read_number_rows
from tralign.errors import ConfigError, DataError
from tralign.images import IMAGE_EXTENSIONS
from tralign.types import ImageRef, Pair

SEASON_DIR = re.compile(r"^season_\d+$")
PLACE_FILE = re.compile(r"^(\d+)$")


def detect(path: Path) -> bool:
    return path.is_dir() and any(SEASON_DIR.match(p.name) and (p / "displacements.txt").exists() for p in path.iterdir())


def _season_images(folder: Path) -> dict[int, Path]:
    images: dict[int, Path] = {}
    for p in folder.iterdir():
        m = PLACE_FILE.match(p.stem)
        if m and p.suffix.lower() in IMAGE_EXTENSIONS:
            images[int(m.group(1))] = p
    return images


def load(
    path: Path,
    protocol: str = "reference",
    reference: str | None = None,
    name: str | None = None,
) -> Dataset:
    path = Path(path)
    seasons = sorted(p for p in path.iterdir() if p.is_dir() and SEASON_DIR.match(p.name))
    if not seasons:
        raise DataError("no season_XX folders", path=path)
    problems: list[DataError] = []
    images: dict[str, dict[int, Path]] = {}
    shifts: dict[str, dict[int, float]] = {}
    for season in seasons:
        images[season.name] = _season_images(season)
        rows, rp = read_number_rows(season / "displacements.txt", min_columns=2, max_columns=2)
        problems += rp
        shifts[season.name] = {i: row[0] for i, row in enumerate(rows) if row}
        for index in sorted(images[season.name]):
            if index >= len(rows):
                problems.append(DataError(f"no displacement line for image {index:09d}", path=season / "displacements.txt"))
    names = [s.name for s in seasons]
    if protocol in ("reference", "first-session"):
        ref = reference or names[0]
        if ref not in names:
            raise ConfigError(f"reference season {ref!r} not among {names}")
        combos = [(ref, s) for s in names if s != ref]
    elif protocol == "all-pairs":
        combos = list(combinations(names, 2))
    else:
        raise ConfigError(f"grief-seasons protocol must be 'reference' or 'all-pairs', not {protocol!r}")
    pairs: list[Pair] = []
    for map_season, live_season in combos:
        places = sorted(set(images[map_season]) | set(images[live_season]))
        for place in places:
            missing = [s for s in (map_season, live_season) if place not in images[s]]
            if missing:
                problems.append(DataError(f"image {place:09d} missing in {', '.join(missing)}", path=path))
                continue
            if place not in shifts[map_season] or place not in shifts[live_season]:
                continue  # its displacement line is malformed or absent: already reported
            pairs.append(
                Pair(
                    id=f"{map_season}-{live_season}/{place:09d}",
                    map_image=ImageRef(images[map_season][place]),
                    live_image=ImageRef(images[live_season][place]),
                    gt_shift=shifts[live_season][place] - shifts[map_season][place],
                    condition=live_season,
                    sequence=live_season,
                    position=place,
                )
            )
    return Dataset(
        name=name or path.name,
        root=path,
        pairs=pairs,
        loader="grief-seasons",
        options={"protocol": protocol, "reference": reference},
        problems=problems,
    )


LOADERS.register("grief-seasons", (detect, load), doc="GRIEF season folders: season_XX/%09d.<ext> + displacements.txt")
