"""GRIEF's place/session layout (e.g. Michigan).

::

    ROOT/images/SSPP.<ext>           SS = session (01..), PP = place (01..)
    ROOT/ground_truth/angles.txt     row = place, column = session: offset of that
                                     session's image relative to a common reference
                                     (row p is place p, column s session s, both from
                                     01; sessions from 00 where a session 00 exists)

The ground truth of a pair is ``gt = angle[live] - angle[map]`` (tralign's
``x_live - x_map``). Extra values at the end of a row are ignored with a warning (Michigan's
row 2 has a stray 13th value). Protocols: ``all-pairs`` (GRIEF: every session pair a < b at
every place, a as map; 330 pairs for Michigan) and ``first-session`` (every session against
the first).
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

IMAGE_NAME = re.compile(r"^(\d{2})(\d{2})$")


def detect(path: Path) -> bool:
    return path.is_dir() and (path / "images").is_dir() and (path / "ground_truth" / "angles.txt").is_file()


def load(path: Path, protocol: str = "all-pairs", name: str | None = None) -> Dataset:
    path = Path(path)
    images: dict[tuple[int, int], Path] = {}
    for p in (path / "images").iterdir():
        m = IMAGE_NAME.match(p.stem)
        if m and p.suffix.lower() in IMAGE_EXTENSIONS:
            images[(int(m.group(1)), int(m.group(2)))] = p
    if not images:
        raise DataError("no SSPP.<ext> images", path=path / "images")
    sessions = sorted({s for s, _ in images})
    places = sorted({p for _, p in images})
    angles_path = path / "ground_truth" / "angles.txt"
    # Column c of angles.txt is session c + base by number, not the c-th session that has images: a session whose
    # images are all gone would otherwise hand its column to the next session (a wrong ground truth, no error).
    base = min(sessions[0], 1)  # sessions count from 01, as places do; from 00 where a session 00 exists
    columns = sessions[-1] - base + 1
    rows, problems = read_number_rows(angles_path, min_columns=columns, max_columns=columns)
    if len(rows) < len(places):
        problems.append(DataError(f"{len(rows)} rows for {len(places)} places", path=angles_path))
    if protocol == "all-pairs":
        combos = list(combinations(sessions, 2))
    elif protocol in ("first-session", "reference"):
        combos = [(sessions[0], s) for s in sessions[1:]]
    else:
        raise ConfigError(f"grief-places protocol must be 'all-pairs' or 'first-session', not {protocol!r}")
    pairs: list[Pair] = []
    for place in places:
        if place < 1:  # row p of angles.txt is place p, from 1: place 00 would read the last row (rows[-1])
            problems.append(DataError(f"place {place:02d}: places are numbered from 01", path=path / "images"))
            continue
        row = rows[place - 1] if place - 1 < len(rows) else []
        if not row:
            continue  # malformed or missing row: reported above
        for map_s, live_s in combos:
            missing = [f"{s:02d}{place:02d}" for s in (map_s, live_s) if (s, place) not in images]
            if missing:
                problems.append(DataError(f"image(s) {', '.join(missing)} missing", path=path / "images"))
                continue
            pairs.append(
                Pair(
                    id=f"p{place:02d}/s{map_s:02d}-s{live_s:02d}",
                    map_image=ImageRef(images[(map_s, place)]),
                    live_image=ImageRef(images[(live_s, place)]),
                    gt_shift=row[live_s - base] - row[map_s - base],
                    condition=f"session_{live_s:02d}",
                    sequence=f"s{map_s:02d}-s{live_s:02d}",
                    position=place,
                )
            )
    return Dataset(
        name=name or path.name, root=path, pairs=pairs, loader="grief-places", options={"protocol": protocol}, problems=problems
    )


LOADERS.register("grief-places", (detect, load), doc="GRIEF places x sessions: images/SSPP.<ext> + ground_truth/angles.txt")
