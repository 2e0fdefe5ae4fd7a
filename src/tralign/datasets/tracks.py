"""Evaluation tracks beyond the single pair: what a robot's map holds besides one image (issue 22).

A track keeps a data set's pairs (same ids, same ground truth) and says which other images
the map of each pair holds. It is its own track: its rows are labelled ``SPEC [TRACK]`` and
never pooled with the single-pair rows of ``SPEC`` (:mod:`tralign.evaluation.tracks` runs it).

``multi-experience`` (places x sessions layouts such as GRIEF's Michigan)
    A *group* is one place: every image of it, in time order (the order of the image paths,
    numbers in them compared as numbers, so ``s9/`` comes before ``s10/``: Michigan's ``SSPP``
    names put the session first). For the pair (taught A, live B) the map
    holds A plus the sessions recorded before B other than A, each with the offset tralign
    estimated for it (see :mod:`tralign.evaluation.tracks` for the exact rule).
``multi-experience-all``
    The same, with every session except B in the map: an upper bound, labelled as such
    (a robot never has the sessions after B).
``sequence`` (sequential layouts: GRIEF seasons, BearNav maps, bags, the thesis layout)
    A group is one map traversal (the folder of its images), its images in path order
    (the order of the pairs' places; without them, of the file names, numbers compared as numbers).
    The map of a pair holds its map image and the map images within +-k places.

No ground truth is read here: groups are made of image references only. An image whose
file is byte-identical to the live image is never a view of that pair (Michigan holds two
such duplicates: 1101 = 1201 and 1103 = 1203); digests make that test possible.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

from tralign.datasets.base import Dataset
from tralign.errors import ConfigError
from tralign.types import ImageRef, Pair

TRACKS = ("multi-experience", "multi-experience-all", "sequence")
#: ``--protocol`` values that are tracks, and the one that names the single-pair protocol
SINGLE = "single"
#: loaders whose images of one place come from several sessions
PLACE_LOADERS = ("grief-places",)


@dataclass(frozen=True, eq=False)
class Group:
    """The images of one place (``multi-experience``) or one map traversal (``sequence``), in order."""

    key: str
    images: tuple[ImageRef, ...]
    digests: tuple[str, ...]
    index: dict[Path, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.index.update({ref.path: i for i, ref in enumerate(self.images)})

    @property
    def labels(self) -> list[str]:
        return [ref.path.stem for ref in self.images]


@dataclass(frozen=True, eq=False)
class Track:
    """A track of one data set: its name and the groups its pairs' maps are made of."""

    name: str
    groups: dict[str, Group]

    @property
    def experiences(self) -> bool:
        return self.name.startswith("multi-experience")

    def group_key(self, pair: Pair) -> str:
        return str(pair.position) if self.experiences else str(pair.map_image.path.parent)

    def locate(self, pair: Pair) -> tuple[Group, int, int | None]:
        """The pair's group, its map image's index there, and its live image's (None: not in the group)."""
        group = self.groups[self.group_key(pair)]
        return group, group.index[pair.map_image.path], group.index.get(pair.live_image.path)


def split_protocol(protocol: str | None) -> tuple[str | None, str | None]:
    """``(loader protocol, track)`` for a ``--protocol`` value: a track name keeps the loader's default."""
    if protocol in TRACKS:
        return None, protocol
    if protocol == SINGLE:
        return None, None
    return protocol, None


def path_order(path: Path | str) -> tuple[tuple[str | int, ...], str]:
    """The key that sorts paths in time order: digit runs compared as numbers (``s9`` before
    ``s10``, ``day2`` before ``day10``), the path itself breaking ties (``s01`` and ``s1``).
    Plain string order put ``s10`` and ``s11`` before ``s2``: the causal track then gave the live
    session 2 a map holding sessions recorded after it."""
    text = str(path)
    parts = re.split(r"(\d+)", text)  # str, digits, str, ...: the same types at the same places
    return tuple(int(p) if i % 2 else p for i, p in enumerate(parts)), text


def file_digest(path: Path) -> str:
    try:
        return hashlib.sha1(Path(path).read_bytes()).hexdigest()
    except OSError:
        return f"unreadable:{path}"  # the evaluation reports the image as bad input


def with_track(dataset: Dataset, name: str) -> Dataset:
    """``dataset`` with the track ``name`` attached (its pairs unchanged)."""
    if name not in TRACKS:
        raise ConfigError(f"unknown track {name!r}; tracks: {', '.join(TRACKS)}")
    if not dataset.pairs:
        raise ConfigError(f"{dataset.name}: no pairs to evaluate on the {name} track")
    if name == "sequence":
        if dataset.loader in PLACE_LOADERS:
            raise ConfigError(
                f"{dataset.name}: the places of a {dataset.loader} layout are not a sequence; use "
                "--protocol multi-experience (sessions of each place) or a sequential layout"
            )
        groups = _sequence_groups(dataset.pairs)
    else:
        groups = _place_groups(dataset)
    return replace(dataset, track=Track(name, groups))


def _group(key: str, refs: list[ImageRef]) -> Group:
    clean = [ImageRef(ref.path, crop=ref.crop, bits=ref.bits) for ref in refs]  # as recorded: no synthetic condition
    return Group(key, tuple(clean), tuple(file_digest(ref.path) for ref in clean))


def _place_groups(dataset: Dataset) -> dict[str, Group]:
    if any(p.position is None for p in dataset.pairs):
        raise ConfigError(f"{dataset.name}: the multi-experience track needs the place (position) of every pair")
    refs: dict[str, dict[Path, ImageRef]] = {}
    for pair in dataset.pairs:
        place = refs.setdefault(str(pair.position), {})
        for ref in (pair.map_image, pair.live_image):
            place.setdefault(ref.path, ref)
    groups = {key: _group(key, [place[p] for p in sorted(place, key=path_order)]) for key, place in refs.items()}
    if all(len(g.images) < 3 for g in groups.values()):
        raise ConfigError(f"{dataset.name}: no place has more than two sessions: nothing to add as an experience")
    return groups


def _sequence_groups(pairs: Iterable[Pair]) -> dict[str, Group]:
    order: dict[str, dict[Path, tuple[float, tuple[tuple[str | int, ...], str]]]] = {}
    refs: dict[Path, ImageRef] = {}
    for pair in pairs:
        ref = pair.map_image
        seq = order.setdefault(str(ref.path.parent), {})
        rank = (float("inf") if pair.position is None else float(pair.position), path_order(ref.path.name))
        seq[ref.path] = min(seq.get(ref.path, rank), rank)
        refs.setdefault(ref.path, ref)
    return {key: _group(key, [refs[p] for p in sorted(seq, key=seq.__getitem__)]) for key, seq in order.items()}


__all__ = ["SINGLE", "TRACKS", "Group", "Track", "split_protocol", "with_track"]
