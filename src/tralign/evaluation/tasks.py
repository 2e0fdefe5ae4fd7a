"""The two tasks of an evaluation, and what they need in the process that runs them.

* :func:`prepare_batch`: load, check and prepare images with one method (``Aligner.prepare``:
  features, embeddings...), or take what the disk cache holds for the same pixels;
* :func:`compare_chunk`: compare pairs of prepared images (``Aligner.compare``) into
  :class:`~tralign.evaluation.rows.ResultRow`.

A task runs in the driver (a serial run), in a pool worker or on a Dask worker. Its first
argument says where it finds its methods and caches: the driver hands a serial task its own
:class:`Workbench` (the methods it built, weights loaded once); a worker process is handed the
run's :class:`TaskSettings` and builds its own workbench from them, once per run settings.

Each pair's ``runtime_ms`` is ``prepare(map) + prepare(live) + compare``, with the prepare
times measured when the image was prepared (also when it came from the disk cache), so
``ms_per_pair`` stays what one standalone alignment costs.
"""

from __future__ import annotations

import copy
import json
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from tralign.errors import DataError
from tralign.evaluation.cache import DiskCache
from tralign.evaluation.options import DEFAULT_MAX_PIXELS, ExecutionOptions
from tralign.evaluation.rows import ResultRow
from tralign.images import check_header_pixels, check_min_size, check_same_size, freeze_arrays
from tralign.images.io import megapixels
from tralign.methods import make_method
from tralign.methods.base import Aligner
from tralign.types import ImageRef, Pair, finite_estimate


@dataclass
class PreparedImage:
    """What ``Aligner.prepare`` returned for one image, how long it took, where it came from."""

    value: Any
    ms: float
    source: str = "computed"  # "computed" | "disk"
    shape: tuple[int, int] | None = None  # (height, width) of the image it was made from


@dataclass(frozen=True)
class FailedImage:
    """An image that could not be prepared: bad input (``error``) or a method that raised (``no-estimate``)."""

    status: str
    reason: str


ImageResult = PreparedImage | FailedImage


@dataclass(frozen=True)
class TaskSettings:
    """What a worker process needs to know to build its :class:`Workbench` (small: sent with every task)."""

    cache_dir: str | None = None
    max_pixels: int | None = DEFAULT_MAX_PIXELS

    @classmethod
    def of(cls, options: ExecutionOptions) -> TaskSettings:
        return cls(str(options.cache_dir) if options.cache_dir else None, options.max_pixels)


class Workbench:
    """The methods (built once each) and the disk cache (opened once) the tasks of a run use
    in one process. Dask's threads of one worker share it, hence the lock."""

    def __init__(
        self, settings: TaskSettings, aligners: dict[str, Aligner] | None = None, tick: Callable[[], None] | None = None
    ):
        self.settings = settings
        #: called before each image a task prepares; the driver's workbench of a serial run writes
        #: the rows it holds then (:meth:`tralign.evaluation.store.RunWriter.flush_if_due`), since
        #: no row comes while it prepares a batch of images
        self.tick = tick or (lambda: None)
        self.disk = DiskCache(settings.cache_dir) if settings.cache_dir else None
        self._aligners = dict(aligners or {})
        self._lock = threading.Lock()

    def aligner(self, spec: str) -> Aligner:
        with self._lock:
            if spec not in self._aligners:
                self._aligners[spec] = make_method(spec)
            return self._aligners[spec]


#: a worker process's workbenches, one per run settings (a long-lived Dask worker serves many runs)
_WORKBENCHES: dict[TaskSettings, Workbench] = {}
_WORKBENCHES_LOCK = threading.Lock()


def workbench_of(bench: Workbench | TaskSettings) -> Workbench:
    """The driver's own workbench, or this worker's for the run's settings (built on first use)."""
    if isinstance(bench, Workbench):
        return bench
    with _WORKBENCHES_LOCK:
        if bench not in _WORKBENCHES:
            _WORKBENCHES[bench] = Workbench(bench)
        return _WORKBENCHES[bench]


class SharedBase:
    """A wrapped method's base aligner whose ``prepare`` goes through the disk cache.

    Entries are those the base method itself writes (same key: pixels + the base
    configuration), so ``sift``, ``sift+sky`` and ``sift+selsearch`` compute each image's
    features once. ``loaded_ms`` adds up what the features read from disk took when they were
    computed, for the pair's prepare time; ``computed`` says whether any were not on disk.
    Everything else is the base aligner's own.
    """

    def __init__(self, base: Aligner, disk: DiskCache):
        self._base, self._disk = base, disk
        self.loaded_ms = 0.0
        self.computed = False

    def prepare(self, img: np.ndarray) -> Any:
        config = plain_config(self._base)
        entry = self._disk.entry(config, img)
        stored = self._disk.load(entry)
        if isinstance(stored, PreparedImage):
            self.loaded_ms += stored.ms
            return stored.value
        self.computed = True
        start = time.perf_counter()
        value = self._base.prepare(img)
        self._disk.store(entry, PreparedImage(value, (time.perf_counter() - start) * 1000), config)
        return value

    def __getattr__(self, name: str) -> Any:
        return getattr(self._base, name)


def with_shared_base(aligner: Aligner, disk: DiskCache) -> tuple[Aligner, list[SharedBase]]:
    """For one image: ``aligner``, or a shallow copy of it whose parts prepare through the disk
    cache, and those parts: the base of a wrapped method (``inner``: sift+sky, sift+abstain...) or
    each member of a fusion (``members``), so that fusions sharing a member, and the member run
    alone, prepare each image once.

    A copy per image, not the method itself changed: the method stays as its owner built it
    (a robot's, another run's), and ``loaded_ms`` belongs to this image alone, whichever
    thread prepares it. Wrappers and fusions keep no state of their own while preparing, so a
    copy behaves as the method does.
    """
    inner = getattr(aligner, "inner", None)
    members = fused_members(aligner)
    view: Any = copy.copy(aligner)
    if members:
        view.members = [SharedBase(m, disk) for m in members]
        return view, view.members
    if isinstance(inner, Aligner):
        view.inner = SharedBase(inner, disk)
        return view, [view.inner]
    return aligner, []


def fused_members(aligner: Aligner) -> list[Aligner]:
    """A fusion's members (each cached under its own entries, the fusion's tuple of them not again), else [].

    Not for a fusion whose members share one XFeat pass (``shared_xfeat``): a member prepared from
    the shared features is not bit-identical to the member preparing alone, so such a fusion is
    cached whole, as any method, and a cached run gives exactly the uncached run's answers."""
    if getattr(aligner, "shared_xfeat", None) is not None:
        return []
    members = getattr(aligner, "members", None)
    if isinstance(members, list) and members and all(isinstance(m, Aligner) for m in members):
        return members
    return []


def plain_config(aligner: Aligner) -> dict[str, Any]:
    """The method's configuration as JSON would give it back: the disk cache's key."""
    config: dict[str, Any] = json.loads(json.dumps(aligner.config(), default=str))
    return config


def check_image_size(img: np.ndarray, ref: ImageRef, max_pixels: int | None) -> None:
    if max_pixels and img.shape[0] * img.shape[1] > max_pixels:
        raise DataError(
            f"image is {img.shape[1]}x{img.shape[0]} ({megapixels(img.shape[0] * img.shape[1])}), above the limit of "
            f"{megapixels(max_pixels)}; downscale it (shifts are in pixels of the image as given) or raise --max-pixels",
            path=ref.path,
        )


def prepare_image(
    aligner: Aligner, ref: ImageRef, disk: DiskCache | None = None, max_pixels: int | None = DEFAULT_MAX_PIXELS
) -> ImageResult:
    """Load, check and prepare one image; the image handed to the method is read-only."""
    try:
        check_header_pixels(ref.path, max_pixels)  # before decoding: a 30000x30000 PNG is 0.9 MB on disk
        img = ref.load(color=aligner.color)
        check_image_size(img, ref, max_pixels)
        check_min_size(img, ref.path)
    except DataError as err:
        return FailedImage("error", str(err))
    img.setflags(write=False)  # every pair containing this image shares what is made from it
    if disk is None:
        return _prepare(aligner, [], img)
    if fused_members(aligner):  # the members' own entries hold it all
        view, parts = with_shared_base(aligner, disk)
        item = _prepare(view, parts, img)
        if isinstance(item, PreparedImage) and not any(part.computed for part in parts):
            item = replace(item, source="disk")  # counted as a disk hit, like any other method's
        return item
    config = plain_config(aligner)
    entry = disk.entry(config, img)
    stored = disk.load(entry)
    if isinstance(stored, PreparedImage):
        return replace(stored, value=freeze_arrays(stored.value), source="disk", shape=_shape(img))
    item = _prepare(*with_shared_base(aligner, disk), img)
    if isinstance(item, PreparedImage):
        disk.store(entry, item, config)
    return item


def _prepare(aligner: Aligner, shared: Sequence[SharedBase], img: np.ndarray) -> ImageResult:
    start = time.perf_counter()
    try:
        value = freeze_arrays(aligner.prepare(img))  # shared by many pairs: no method may write to it
    except DataError as err:  # bad input found by the method (e.g. its model file): retried by the next run
        return FailedImage("error", str(err))
    except Exception as err:  # a method that crashes on an image has failed on its pairs
        return FailedImage("no-estimate", f"method raised {type(err).__name__}: {err}")
    return PreparedImage(value, (time.perf_counter() - start) * 1000 + sum(part.loaded_ms for part in shared), shape=_shape(img))


def _shape(img: np.ndarray) -> tuple[int, int]:
    return int(img.shape[0]), int(img.shape[1])


def prepare_batch(bench: Workbench | TaskSettings, spec: str, refs: list[ImageRef]) -> list[ImageResult]:
    """Prepare ``refs`` with method ``spec``. Several images per task: a Dask task costs
    milliseconds of scheduling on a busy machine."""
    bench = workbench_of(bench)
    aligner = bench.aligner(spec)
    items = []
    for ref in refs:
        bench.tick()
        items.append(prepare_image(aligner, ref, bench.disk, bench.settings.max_pixels))
    return items


def compare_chunk(
    bench: Workbench | TaskSettings, spec: str, dataset: str, pairs: list[Pair], images: dict[str, Any]
) -> list[ResultRow]:
    """Compare ``pairs`` of data set ``dataset`` with method ``spec``, one row each.

    ``images`` by image key: an :data:`ImageResult`, or ``(batch, index)`` where Dask has put
    the prepared batch of a :class:`~tralign.evaluation.remote.RemoteImage` in place of its future.
    """
    aligner = workbench_of(bench).aligner(spec)
    items = {key: item[0][item[1]] if isinstance(item, tuple) else item for key, item in images.items()}
    rows = []
    for pair in pairs:
        row = ResultRow.of(dataset, aligner.name, pair)
        map_item, live_item = items[pair.map_image.key], items[pair.live_image.key]
        if isinstance(map_item, FailedImage) or isinstance(live_item, FailedImage):
            failure = next(item for item in (map_item, live_item) if isinstance(item, FailedImage))
            rows.append(row.failed(failure.status, failure.reason))
            continue
        mismatch = size_mismatch(map_item, live_item, pair)
        if mismatch:
            rows.append(row.failed("error", mismatch))
            continue
        start = time.perf_counter()
        try:
            estimate = aligner.compare(map_item.value, live_item.value)
        except Exception as err:
            rows.append(row.failed("no-estimate", f"method raised {type(err).__name__}: {err}"))
            continue
        rows.append(row.measured(finite_estimate(estimate), map_item.ms, live_item.ms, (time.perf_counter() - start) * 1000))
    return rows


def prepare_and_compare(bench: Workbench | TaskSettings, spec: str, dataset: str, pairs: list[Pair]) -> list[ResultRow]:
    """Prepare the images of ``pairs`` and compare them, in one task: a pair run again after
    its worker died on Dask, where the prepared images it had are lost with that worker."""
    workbench = workbench_of(bench)
    aligner = workbench.aligner(spec)
    images: dict[str, ImageResult] = {}
    for ref in (ref for pair in pairs for ref in (pair.map_image, pair.live_image)):
        if ref.key not in images:
            images[ref.key] = prepare_image(aligner, ref, workbench.disk, workbench.settings.max_pixels)
    return compare_chunk(workbench, spec, dataset, pairs, images)


def size_mismatch(map_item: PreparedImage, live_item: PreparedImage, pair: Pair) -> str | None:
    """Why a pair cannot be compared (map and live of different sizes: a shift would be in
    other units), as the API says it (:func:`tralign.images.check_same_size`); None when it can."""
    if map_item.shape is None or live_item.shape is None:
        return None
    try:
        check_same_size(map_item.shape, live_item.shape)
    except DataError as err:
        return f"{pair.live_image.path}: {err}"
    return None
