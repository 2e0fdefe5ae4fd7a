"""The streaming API: an aligner that a robot calls once per camera frame, and a map of places.

Sign convention: every shift is ``x_live - x_map`` in pixels of the images as given (positive:
the scene moved right in the live image, i.e. the robot is turned left of the taught heading).

>>> import tralign
>>> a = tralign.load_method("star-brief")          # doctest: +SKIP
>>> a.set_map(map_img)                              # per-image work done once
>>> est = a.align(live_img)                         # per frame: Estimate (shift None = no estimate)

Input checks happen here, at the boundary, so that a wrong image gives a clear error instead
of an OpenCV assertion or a silently wrong shift: images must be ``uint8`` numpy arrays,
grayscale ``(H, W)`` / ``(H, W, 1)`` or BGR ``(H, W, 3)``; BGRA ``(H, W, 4)`` is converted to
BGR (documented conversion, nothing is lost but alpha). Float images are rejected (their scale,
``[0, 1]`` or ``[0, 255]``, cannot be told reliably); the message says how to convert. A live
image must have the size of the map image it is aligned against: the methods measure shifts in
pixels of the images as given, so a different size would give a shift in other units.

Thread safety: a :class:`StreamingAligner` is safe to share between threads (a lock serialises
``set_map`` and ``align``; ``align`` uses the map that was set when it started), but calls do
not run in parallel. For parallel work use one ``load_method`` per thread; for one frame's
work in several threads, ``load_method(spec, threads=N)`` (``fuse``'s members).
"""

from __future__ import annotations

import bisect
import math
import numbers
import re
import threading
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tralign.errors import ConfigError, DataError
from tralign.files import read_csv_rows
from tralign.images.io import MIN_SIZE, check_same_size, uint8_hint  # the API's checks are also the evaluation's
from tralign.types import Estimate, finite_estimate

if TYPE_CHECKING:
    from tralign.datasets.experiences import Experience


def check_image(img: Any, what: str = "image") -> np.ndarray:
    """``img`` as a uint8 grayscale or BGR array, or a :class:`DataError` saying what is wrong."""
    if not isinstance(img, np.ndarray):
        raise DataError(f"{what} must be a numpy array, not {type(img).__name__}")
    if img.dtype != np.uint8:
        raise DataError(f"{what} must be uint8, not {img.dtype}{uint8_hint(img.dtype)}")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 4:
        import cv2  # imported on use: `import tralign` stays light

        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise DataError(f"{what} must be grayscale (H, W) or BGR (H, W, 3), not shape {img.shape}")
    height, width = img.shape[:2]
    if width < MIN_SIZE[0] or height < MIN_SIZE[1]:
        raise DataError(f"{what} is {width}x{height} px, smaller than {MIN_SIZE[0]}x{MIN_SIZE[1]}")
    return np.ascontiguousarray(img)


def views_method(method: Any) -> Any:
    """The method inside ``method`` that takes a place's views (``multi``), also under the
    modifier that may wrap it (``multi:min_confidence=C``, ``multi+abstain``); None if there is none."""
    while method is not None and not getattr(method, "takes_views", False):
        method = getattr(method, "inner", None)
    return method


def _for_method(img: np.ndarray, color: bool) -> np.ndarray:
    from tralign.images import as_channels

    return as_channels(img, color)


def _owned(img: np.ndarray, given: Any) -> np.ndarray:
    """``img`` (the method's input made from the caller's array ``given``), copied if it is still
    the caller's memory: a prepared map outlives the call, and some preparations keep the image
    itself (``+mimic``, the default ``fuse``'s XFeat members, re-tone it for a glared frame), so a
    camera loop that reuses its frame buffer would change the map under a kept PreparedMap."""
    if isinstance(given, np.ndarray) and np.shares_memory(img, given):
        return img.copy()
    return img


@dataclass(frozen=True)
class PreparedMap:
    """A map image after the method's per-image work, with the size live images must have and
    the spec of the method that prepared it (:meth:`StreamingAligner.use_map` takes it only into
    an aligner of that spec; ``""``: not checked)."""

    shape: tuple[int, int]  # (height, width)
    prepared: Any = field(repr=False)  # features or an embedding: thousands of numbers in a repr
    method: str = ""


class StreamingAligner:
    """A method in a robot's loop: prepare the map image once, then align frame after frame.

    ``align(live)`` returns an :class:`~tralign.types.Estimate` with ``shift = x_live - x_map``
    (pixels) or ``shift=None`` ("no estimate"). See the module docstring for input checks and
    thread safety.
    """

    def __init__(self, method: Any, spec: str = ""):
        self.method = method
        self.spec = spec or getattr(method, "name", "")
        self._map: PreparedMap | None = None
        self._lock = threading.Lock()

    def prepare_map(self, map_img: np.ndarray) -> PreparedMap:
        """The per-image work on a map image, to keep and reuse with :meth:`use_map` (it holds no
        reference to ``map_img``: the caller may reuse that buffer)."""
        img = check_image(map_img, "map image")
        own = _owned(_for_method(img, self.method.color), map_img)
        return PreparedMap(img.shape[:2], self.method.prepare(own), self.spec)

    def use_map(self, prepared: PreparedMap) -> None:
        """Align the next frames against ``prepared`` (from :meth:`prepare_map` or
        :meth:`prepare_place` of an aligner of the same spec, e.g. another thread's)."""
        if not isinstance(prepared, PreparedMap):
            raise ConfigError(f"use_map takes a PreparedMap (from prepare_map(img)), not {type(prepared).__name__}")
        if prepared.method and prepared.method != self.spec:
            # another method's features or embedding: an AttributeError or OpenCV assertion deep in
            # the comparison, or, between related methods (star-brief, grief-star-brief), a wrong shift
            raise ConfigError(
                f"this map was prepared by {prepared.method!r}; this aligner is {self.spec!r}: prepare it with this aligner"
            )
        with self._lock:
            self._map = prepared

    def set_map(self, map_img: np.ndarray) -> None:
        """Prepare ``map_img`` (features, embedding...) once; later frames are aligned to it."""
        self.use_map(self.prepare_map(map_img))

    def prepare_place(self, place: Place) -> PreparedMap:
        """A map place ready for :meth:`use_map`: for a method that takes several views
        (``multi:inner=...``), its taught image, its experiences and its neighbours (what
        :meth:`Map.at` gave it), each with its offset to the taught image; for any other
        method, its taught image alone (as :meth:`prepare_map`)."""
        taught = self.prepare_map(place.load(color=self.method.color))
        multi = views_method(self.method)
        if multi is None:
            return taught
        from tralign.methods.experience import place_views

        def prepared(given: np.ndarray, what: str) -> Any:
            img = check_image(given, what)
            check_same_size(taught.shape, img.shape)
            return self.method.prepare(_owned(_for_method(img, self.method.color), given))

        return PreparedMap(taught.shape, place_views(multi, taught.prepared, place, prepared), self.spec)

    def align(self, live_img: np.ndarray) -> Estimate:
        """Align one live frame against the current map image."""
        with self._lock:
            current = self._map
            if current is None:
                raise ConfigError("no map image: call set_map(img) before align(live)")
            img = check_image(live_img, "live image")
            check_same_size(current.shape, img.shape)
            live = _for_method(img, self.method.color)
            compare_live = getattr(self.method, "compare_live", None)  # fuse: the frame prepared as far as its cascade goes
            if compare_live is not None:
                estimate = compare_live(current.prepared, live)
            else:
                estimate = self.method.compare(current.prepared, self.method.prepare(live))
            # as in an evaluation: a NaN shift is "no estimate", or the controller sent the robot a NaN turn
            return finite_estimate(estimate)

    def __repr__(self) -> str:
        return f"<tralign.StreamingAligner {self.spec}>"


def load_method(spec: str, threads: int | None = None) -> StreamingAligner:
    """A fresh :class:`StreamingAligner` for a method spec (``tralign list`` shows them).

    ``threads``: how many threads one frame may use for the parts of a method that run
    independently (``fuse``'s stages, see ``tralign.methods.fuse_stages``, also as ``multi``'s
    inner method, there for every view of the place); the answers do not change. None or 1: one
    after another. The libraries' own threads (OpenCV, torch, BLAS) are left as the process set them.
    """
    from tralign.methods import make_method

    # numbers.Integral: np.int64(2) is a whole number too (it was refused as "not np.int64(2)")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1):
        raise ConfigError(f"threads must be a whole number >= 1, not {threads!r}")
    threads = None if threads is None else int(threads)
    method = make_method(spec)
    for part in threaded_parts(method):
        if threads is not None:
            part.threads = threads
    return StreamingAligner(method, spec)


def threaded_parts(method: Any) -> list[Any]:
    """``method`` and the methods inside it (through modifiers such as ``fuse+abstain`` and
    ``multi``'s inner method) that run parts of one frame in threads of their own: those that
    ``load_method(spec, threads=N)`` gives N threads. Empty for a method that has none."""
    parts = []
    while method is not None:
        if hasattr(method, "threads"):
            parts.append(method)
        method = getattr(method, "inner", None)
    return parts


# --- maps of many places ------------------------------------------------------------------


@dataclass
class Place:
    """One map place: the distance along the taught path (m) and its image (loaded lazily).

    ``experiences`` are later images of the place with their offsets to this (taught) image
    (:meth:`Map.add_experience`); ``neighbours`` the places within +-k of it, as
    ``(steps, place)`` with ``steps`` negative before it, filled by :meth:`Map.at` when asked.
    """

    distance: float
    path: Path | None = None
    image: np.ndarray | None = field(default=None, repr=False)
    index: int = 0
    experiences: list[Experience] = field(default_factory=list, repr=False)
    neighbours: tuple[tuple[int, Place], ...] = field(default=(), repr=False)

    def load(self, color: bool = False) -> np.ndarray:
        if self.image is not None:
            return _for_method(check_image(self.image, f"map image at {self.distance:.3f} m"), color)
        if self.path is None:
            raise DataError(f"map place at {self.distance:.3f} m has neither an image nor a path")
        from tralign.images import load_image

        return load_image(self.path, color=color)


def check_distances(places: list[Place]) -> None:
    """A DataError naming the place's file unless every distance is a finite number: a map
    place at ``nan`` m (an image named ``nan.jpg``) sorts anywhere and makes :meth:`Map.at`
    pick the wrong place."""
    for place in places:
        if not isinstance(place.distance, numbers.Real) or not math.isfinite(place.distance):
            raise DataError(f"map place distance {place.distance!r} is not a finite number of metres", path=place.path)


def check_spacing(spacing_m: Any) -> None:
    if isinstance(spacing_m, bool) or not isinstance(spacing_m, numbers.Real) or not math.isfinite(spacing_m) or spacing_m <= 0:
        raise ConfigError(f"spacing_m must be a finite number of metres > 0, not {spacing_m!r}")


class Map:
    """Map places ordered by distance; :meth:`at` picks the nearest one (as BearNav's map
    preprocessor does).

    ``Map.from_folder`` reads:

    * a folder written by ``tralign import-bag`` (``consolidated.csv`` with ``distance_m``);
      ``traversal`` picks one (default: the first in the file);
    * a stroll_bearnav map folder (``<prefix>_<distance>.yaml`` with an ``Image`` node);
      ``traversal`` is the prefix (default: the first in sorted order);
    * a GRIEF season folder (``season_00/000000000.jpg`` ...: image ``i`` at ``i * spacing_m``);
      ``traversal`` is the season (default ``season_00``);
    * any folder of images named by their distance in metres (``12.5.png``).
    """

    def __init__(self, places: list[Place], traversal: str = "", folder: str | Path | None = None):
        if not places:
            raise DataError("a map needs at least one place")
        check_distances(places)
        self.places = sorted(places, key=lambda p: p.distance)
        for i, place in enumerate(self.places):
            place.index = i
        self._distances = [p.distance for p in self.places]
        self.traversal = traversal  # the taught traversal of a folder that holds several ("" if one)
        self.folder = None if folder is None else Path(folder)  # where experiences are saved

    def __len__(self) -> int:
        return len(self.places)

    def __repr__(self) -> str:
        where = "" if self.folder is None else f" from {str(self.folder)!r}"
        traversal = f" traversal {self.traversal!r}" if self.traversal else ""
        n_exp = sum(len(p.experiences) for p in self.places)
        return (
            f"<tralign.Map {len(self.places)} places at {self._distances[0]:g}..{self._distances[-1]:g} m{traversal}"
            f"{where}, {n_exp} experiences>"
        )

    @property
    def length_m(self) -> float:
        return self._distances[-1] - self._distances[0]

    def at(self, distance: float, k: int = 0) -> Place:
        """The place nearest to ``distance`` (m); ties go to the earlier place. With ``k > 0``
        the place comes with its neighbourhood: ``neighbours`` holds the places within +-k.
        A distance before the first place or past the last gives that place; a non-finite one
        is a :class:`DataError` (NaN compares with nothing, and used to give the first place)."""
        if isinstance(distance, bool) or not isinstance(distance, numbers.Real) or not math.isfinite(distance):
            raise DataError(f"map distance {distance!r} is not a finite number of metres")
        i = bisect.bisect_left(self._distances, distance)
        if i == 0:
            place = self.places[0]
        elif i == len(self.places):
            place = self.places[-1]
        else:
            before, after = self.places[i - 1], self.places[i]
            place = after if after.distance - distance < distance - before.distance else before
        return self.neighbourhood(place.index, k) if k else place

    def neighbourhood(self, index: int, k: int) -> Place:
        """Place ``index`` with the places within +-k steps as its ``neighbours`` (nearest first)."""
        if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 0:
            # k=1.7 was taken as 1 and k=-1 as 0 silently, k="2" a TypeError, k=inf an OverflowError
            raise ConfigError(f"k (neighbours on each side) must be a whole number >= 0, not {k!r}")
        if isinstance(index, bool) or not isinstance(index, numbers.Integral) or not 0 <= index < len(self.places):
            # -1 gave the last place with place 0 (the start of the path) as its neighbour +1
            raise DataError(f"place index {index!r} is not one of this map's 0..{len(self.places) - 1}")
        index, k = int(index), int(k)
        place = self.places[index]
        if k == 0:
            return place
        # no place is more than len(places) steps away: k=10**18 (a multi spec's k) looped that often
        reach = min(k, len(self.places))
        steps = [s for d in range(1, reach + 1) for s in (-d, d) if 0 <= index + s < len(self.places)]
        return replace(place, neighbours=tuple((s, self.places[index + s]) for s in steps))

    def add_experience(
        self,
        place: int | Place,
        image: np.ndarray,
        offset: float | None,
        label: str,
        confidence: float | None = None,
        method: str = "",
    ) -> Experience:
        """Add a later image of map place ``place`` (its index, or the place) as an experience.

        ``offset`` is ``x_image - x_taught`` in pixels *as tralign estimated it* when the image
        was aligned (a repeat's estimate against this place): never ground truth. An estimate
        without a shift cannot make an experience. :meth:`save_experiences` writes them.
        """
        from tralign.datasets.experiences import add

        if isinstance(place, Place):
            index = place.index
        elif isinstance(place, numbers.Integral) and not isinstance(place, bool):
            index = int(place)
        else:  # int(12.3) would put it at place 12 silently: a distance is not an index
            raise DataError(f"place must be a place index (int) or a Place, not {place!r}: use map.at(distance) for a distance")
        # a copy: a camera loop that reuses its frame buffer would otherwise change the experience
        # (and save a later frame under this offset); ExperienceRecorder copies for the same reason
        image = np.array(check_image(image, f"experience {label}"), copy=True)
        return add(self, index, image, offset, label, confidence, method)

    def save_experiences(self, folder: str | Path | None = None) -> Path:
        """Write the experiences to ``folder`` (default: the folder the map was read from);
        the index file's path. See :mod:`tralign.datasets.experiences` for the format."""
        from tralign.datasets.experiences import save

        target = Path(folder) if folder is not None else self.folder
        if target is None:
            raise ConfigError("this map was not read from a folder: name the folder to save its experiences in")
        return save(self, target)

    @classmethod
    def from_images(cls, images: list[np.ndarray], spacing_m: float = 1.0) -> Map:
        """Image ``k`` at ``k * spacing_m`` metres."""
        check_spacing(spacing_m)  # 0 put every place at 0 m (at() always gave the first), < 0 reversed them
        return cls([Place(k * spacing_m, image=img) for k, img in enumerate(images)])

    @classmethod
    def from_folder(cls, folder: str | Path, traversal: str | None = None, spacing_m: float | None = None) -> Map:
        """The map in ``folder`` (layouts: see the class docstring), with the experiences of its
        traversal that ``folder/experiences/`` holds (:mod:`tralign.datasets.experiences`), if any.

        ``spacing_m`` (default 1 m) is for a GRIEF season folder only, and ``traversal`` for the
        layouts that hold several: given for a folder whose images carry their own distances,
        either is a :class:`ConfigError` (it used to be ignored, e.g. a ``season_00`` folder given
        itself with ``spacing_m=0.5`` put image 10 at 10 m)."""
        folder = Path(folder)
        if spacing_m is not None:
            check_spacing(spacing_m)
        if not folder.is_dir():
            raise DataError("map folder not found", path=folder)
        map_ = cls._read_folder(folder, traversal, spacing_m)
        map_.folder = folder
        from tralign.datasets.experiences import load

        load(map_, folder)
        return map_

    @classmethod
    def _read_folder(cls, folder: Path, traversal: str | None, spacing_m: float | None) -> Map:
        seasons = sorted(p for p in folder.iterdir() if p.is_dir() and re.fullmatch(r"season_\d+", p.name))
        from tralign.datasets import bearnav

        if spacing_m is not None and (not seasons or (folder / "consolidated.csv").is_file() or bearnav.detect(folder)):
            raise ConfigError(
                f"spacing_m applies to a GRIEF season folder (season_00/000000000.jpg ...) only; the images of {folder} "
                "carry their own distances (for a season folder itself, give the folder that holds it)"
            )
        if (folder / "consolidated.csv").is_file():
            return cls._from_consolidated(folder, traversal)
        if bearnav.detect(folder):
            return cls._from_bearnav(folder, traversal)
        if seasons:
            season = traversal or seasons[0].name
            map_ = cls._numbered(folder / season, 1.0 if spacing_m is None else spacing_m, index_names=True)
            map_.traversal = season
            return map_
        if traversal:
            raise ConfigError(
                f"{folder} holds one traversal (images named by their distance): traversal={traversal!r} does not apply"
            )
        return cls._numbered(folder, 1.0, index_names=False)

    @classmethod
    def _from_consolidated(cls, folder: Path, traversal: str | None) -> Map:
        csv_path = folder / "consolidated.csv"
        rows = read_csv_rows(csv_path)  # a regular file, bounded, UTF-8
        if not rows:  # the header alone: what a teach that kept no frame writes
            raise DataError(
                "no map places: the file has no rows (a teach or import that kept no frame: check the image and odometry topics)",
                path=csv_path,
            )
        if any(column not in rows[0] for column in ("distance_m", "traversal", "image")):
            raise DataError("no distance_m, traversal or image column (write the map with `tralign import-bag`)", path=csv_path)
        name = traversal or rows[0]["traversal"]
        places = []
        for line, row in enumerate(rows, start=2):
            if row["traversal"] != name:
                continue
            if not isinstance(row["image"], str) or not isinstance(row["distance_m"], str):
                raise DataError("row has fewer fields than the header", path=csv_path, line=line)
            try:
                distance = float(row["distance_m"])
            except ValueError:
                raise DataError(
                    f"distance_m {row['distance_m']!r} is not a number (bag without odometry?)", path=csv_path, line=line
                ) from None
            if not math.isfinite(distance):  # refused later by Place, naming the image and not this line
                raise DataError(f"distance_m {row['distance_m']!r} is not a finite number", path=csv_path, line=line)
            places.append(Place(distance, path=folder / row["image"]))
        if not places:
            raise DataError(f"no rows of traversal {name!r}", path=csv_path)
        return cls(places, traversal=name)

    @classmethod
    def _from_bearnav(cls, folder: Path, prefix: str | None) -> Map:
        from tralign.datasets.bearnav import _map_files, read_map

        groups = _map_files(folder)
        prefix = sorted(groups)[0] if prefix is None else prefix
        if prefix not in groups:
            raise ConfigError(f"no BearNav map prefix {prefix!r} in {folder}; prefixes: {sorted(groups)}")
        places = []
        for path in groups[prefix]:
            m = read_map(path, features=False)
            if not m.has_image:
                raise DataError("map file holds keypoints only, no image: the streaming API needs images", path=path)
            places.append(Place(m.distance, path=path))
        return cls(places, traversal=prefix)

    @classmethod
    def _numbered(cls, folder: Path, spacing_m: float, index_names: bool) -> Map:
        from tralign.images import IMAGE_EXTENSIONS

        if not folder.is_dir():
            raise DataError("map folder not found", path=folder)
        places = []
        for path in sorted(folder.iterdir()):
            if path.suffix.lower() not in IMAGE_EXTENSIONS:
                continue
            try:
                value = float(path.stem)
            except ValueError:
                raise DataError("image name is not a distance or place number", path=path) from None
            places.append(Place(value * spacing_m if index_names else value, path=path))
        if not places:
            raise DataError("no images named by distance or place number", path=folder)
        return cls(places)


__all__ = [
    "MIN_SIZE",
    "Map",
    "Place",
    "PreparedMap",
    "StreamingAligner",
    "check_image",
    "check_same_size",
    "load_method",
    "views_method",
]
