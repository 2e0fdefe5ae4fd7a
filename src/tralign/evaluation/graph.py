"""An evaluation as a two-stage task graph: prepare each image once, then compare pairs.

For one method, pairs are taken in blocks (in :func:`~tralign.evaluation.cache.locality_indices`).
Stage 1 prepares the block's images that are not in the driver's bounded memory cache
(in parallel over images); stage 2 compares the block's pairs with those prepared images
(in parallel over pairs, in chunks). The next block's images are submitted before this
block's comparisons are collected, so the workers do not wait at block boundaries. Memory
is bounded by the cache plus one block, not by the number of pairs, and an image leaves the
cache as soon as no later pair of the run needs it.

On an executor that keeps results where they were computed (Dask), the driver receives only
a description of each prepared image (its size, or why it failed) and passes the image's
future to the comparisons, so features go from worker to worker, not through the driver.

Each pair's ``runtime_ms`` is still ``prepare(map) + prepare(live) + compare``, with the
prepare times measured when the image was prepared (also when it came from the disk cache),
so ``ms_per_pair`` stays what one standalone alignment costs.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from bisect import bisect_right
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tralign.errors import DataError
from tralign.evaluation.cache import DEFAULT_MAX_PIXELS, DiskCache, MemoryCache, nbytes
from tralign.evaluation.executors import Executor
from tralign.images import check_header_pixels, freeze_arrays
from tralign.methods import make_method
from tralign.methods.base import Aligner
from tralign.types import Estimate, ImageRef, Pair

#: pairs per block of the graph, per comparison task, and blocks open at once
BLOCK_PAIRS = 32
CHUNK_PAIRS = 8
LOOKAHEAD_BLOCKS = 2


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

# Aligners built in this process (a worker builds each spec once; the driver registers its own).
_ALIGNERS: dict[str, Aligner] = {}
_SAVED = threading.local()  # prepare time of base features read from disk, per thread


def aligner_for(spec: str, cache_dir: str | None = None) -> Aligner:
    if spec not in _ALIGNERS:
        _ALIGNERS[spec] = make_method(spec)
    aligner = _ALIGNERS[spec]
    inner = getattr(aligner, "inner", None)
    if cache_dir and isinstance(inner, Aligner) and not isinstance(inner, SharedBase):
        # sift+sky, sift+selsearch... prepare the same base features as sift: share them on disk.
        aligner.inner = SharedBase(inner, DiskCache(cache_dir))  # type: ignore[attr-defined]
    return aligner


class SharedBase:
    """A wrapped method's base aligner whose ``prepare`` goes through the disk cache.

    Entries are those ``sift`` itself writes (same key: pixels + the base configuration), so
    ``sift``, ``sift+sky`` and ``sift+selsearch`` compute each image's features once. The
    time the base features took when computed is added back to the pair's prepare time.
    Everything else is the base aligner's own.
    """

    def __init__(self, base: Aligner, disk: DiskCache):
        self._base, self._disk = base, disk

    def prepare(self, img: np.ndarray) -> Any:
        config = json.loads(json.dumps(self._base.config(), default=str))
        entry = self._disk.entry(config, img)
        stored = self._disk.load(entry)
        if isinstance(stored, PreparedImage):
            _SAVED.ms = getattr(_SAVED, "ms", 0.0) + stored.ms
            return stored.value
        start = time.perf_counter()
        value = self._base.prepare(img)
        self._disk.store(entry, PreparedImage(value, (time.perf_counter() - start) * 1000), config)
        return value

    def __getattr__(self, name: str) -> Any:
        return getattr(self._base, name)


def check_image_size(img: np.ndarray, ref: ImageRef, max_pixels: int | None) -> None:
    if max_pixels and img.shape[0] * img.shape[1] > max_pixels:
        raise DataError(
            f"image is {img.shape[1]}x{img.shape[0]} ({img.shape[0] * img.shape[1] / 1e6:.1f} MP), above the limit of "
            f"{max_pixels / 1e6:.1f} MP; downscale it (shifts are in pixels of the image as given) or raise --max-pixels",
            path=ref.path,
        )


def check_min_size(img: np.ndarray, ref: ImageRef) -> None:
    """The API's lower bound (:data:`tralign.api.MIN_SIZE`): a 4x4 image is bad input, not a method failure."""
    from tralign.api import MIN_SIZE

    if img.shape[1] < MIN_SIZE[0] or img.shape[0] < MIN_SIZE[1]:
        raise DataError(f"image is {img.shape[1]}x{img.shape[0]} px, smaller than {MIN_SIZE[0]}x{MIN_SIZE[1]}", path=ref.path)


def check_pair_sizes(map_item: ImageResult, live_item: ImageResult, pair: Pair) -> str | None:
    """Why a pair cannot be compared (map and live of different sizes: a shift would be in
    other units), as :func:`tralign.api.check_same_size` says it; None when it can."""
    from tralign.api import check_same_size

    if not isinstance(map_item, PreparedImage) or not isinstance(live_item, PreparedImage):
        return None
    if map_item.shape is None or live_item.shape is None:
        return None
    try:
        check_same_size(map_item.shape, live_item.shape)
    except DataError as err:
        return f"{pair.live_image.path}: {err}"
    return None


def prepare_image(
    aligner: Aligner, ref: ImageRef, disk: DiskCache | None = None, max_pixels: int | None = DEFAULT_MAX_PIXELS
) -> ImageResult:
    """Load, check and prepare one image; the image handed to the method is read-only."""
    try:
        check_header_pixels(ref.path, max_pixels)  # before decoding: a 30000x30000 PNG is 0.9 MB on disk
        img = ref.load(color=aligner.color)
        check_image_size(img, ref, max_pixels)
        check_min_size(img, ref)
    except DataError as err:
        return FailedImage("error", str(err))
    img.setflags(write=False)  # every pair containing this image shares what is made from it
    shape = (int(img.shape[0]), int(img.shape[1]))
    entry = config = None
    if disk is not None:
        config = json.loads(json.dumps(aligner.config(), default=str))
        entry = disk.entry(config, img)
        stored = disk.load(entry)
        if isinstance(stored, PreparedImage):
            return replace(stored, value=freeze_arrays(stored.value), source="disk", shape=shape)
    _SAVED.ms = 0.0
    start = time.perf_counter()
    try:
        value = freeze_arrays(aligner.prepare(img))  # shared by many pairs: no method may write to it
    except DataError as err:  # bad input found by the method (e.g. its model file): retried by the next run
        return FailedImage("error", str(err))
    except Exception as err:  # a method that crashes on an image has failed on its pairs
        return FailedImage("no-estimate", f"method raised {type(err).__name__}: {err}")
    item = PreparedImage(value, (time.perf_counter() - start) * 1000 + _SAVED.ms, shape=shape)
    if disk is not None and entry is not None:
        disk.store(entry, item, config or {})
    return item


def prepare_task(spec: str, ref: ImageRef, cache_dir: str | None, max_pixels: int | None) -> ImageResult:
    return prepare_image(aligner_for(spec, cache_dir), ref, DiskCache(cache_dir) if cache_dir else None, max_pixels)


def prepare_batch_task(spec: str, refs: list[ImageRef], cache_dir: str | None, max_pixels: int | None) -> list[ImageResult]:
    # Several images per task: a Dask task costs milliseconds of scheduling on a busy machine.
    return [prepare_task(spec, ref, cache_dir, max_pixels) for ref in refs]


@dataclass(frozen=True)
class RemoteImage:
    """A prepared image that stays on the worker that prepared it (Dask): item ``index`` of the
    batch behind ``batch`` (a future). Comparisons receive the future, so the features travel
    from worker to worker and never through the driver; ``nbytes`` is what the worker holds."""

    batch: Any
    index: int
    nbytes: int


def describe_batch(items: list[ImageResult]) -> list[tuple[ImageResult, int]]:
    """What the driver needs to know of prepared images without receiving them: each one
    without its value (failures as they are), and the bytes its value holds."""
    return [(replace(item, value=None), nbytes(item.value)) if isinstance(item, PreparedImage) else (item, 0) for item in items]


def held_bytes(item: Any) -> int:
    """Bytes an entry of the graph's memory cache stands for (on a worker, for a remote image)."""
    return item.nbytes if isinstance(item, RemoteImage) else nbytes(item)


def pair_row(dataset_name: str, method: str, pair: Pair) -> dict[str, Any]:
    return {
        "dataset": dataset_name,
        "method": method,
        "pair_id": pair.id,
        "condition": pair.condition,
        "sequence": pair.sequence,
        "position": pair.position,
        "tags": ";".join(pair.tags),
        "gt": pair.gt_shift,
        "map_path": str(pair.map_image.key),
        "live_path": str(pair.live_image.key),
    }


def compare_pair(
    aligner: Aligner, map_item: ImageResult, live_item: ImageResult, dataset_name: str, pair: Pair
) -> dict[str, Any]:
    row = pair_row(dataset_name, aligner.name, pair)
    for item in (map_item, live_item):
        if isinstance(item, FailedImage):
            row.update(status=item.status, reason=item.reason, finished_at=time.time())
            return row
    mismatch = check_pair_sizes(map_item, live_item, pair)
    if mismatch:
        row.update(status="error", reason=mismatch, finished_at=time.time())
        return row
    assert isinstance(map_item, PreparedImage) and isinstance(live_item, PreparedImage)
    start = time.perf_counter()
    try:
        estimate = aligner.compare(map_item.value, live_item.value)
    except Exception as err:
        row.update(status="no-estimate", reason=f"method raised {type(err).__name__}: {err}", finished_at=time.time())
        return row
    compare_ms = (time.perf_counter() - start) * 1000
    estimate = finite_estimate(estimate)
    error = None
    if estimate.shift is not None and pair.gt_shift is not None:
        error = abs(estimate.shift - pair.gt_shift)
    row.update(
        estimate=estimate.shift,
        abs_error=error,
        status="ok" if estimate.found else "no-estimate",
        reason=estimate.reason,
        matches=estimate.n_matches,
        inliers=estimate.n_inliers,
        score=estimate.score,
        confidence=estimate.confidence,
        runtime_ms=map_item.ms + live_item.ms + compare_ms,
        prepare_map_ms=map_item.ms,
        prepare_live_ms=live_item.ms,
        compare_ms=compare_ms,
        backend=str(estimate.info.get("backend", "")),
        finished_at=time.time(),
    )
    return row


def finite_estimate(estimate: Estimate) -> Estimate:
    """``estimate``, or "no estimate" when its shift is NaN or infinite: a method's numeric
    accident must count as its failure, not as an answer that breaks every statistic."""
    shift = estimate.shift
    if shift is None or (isinstance(shift, (int, float, np.floating, np.integer)) and np.isfinite(shift)):
        return estimate
    return replace(estimate, shift=None, reason=f"method returned a non-finite shift ({shift!r})")


def compare_task(spec: str, dataset_name: str, pairs: list[Pair], images: dict[str, Any]) -> list[dict[str, Any]]:
    """Compare ``pairs``; ``images`` by key: an ImageResult, or ``(batch, index)`` where Dask has
    put the batch of a :class:`RemoteImage` in place of its future."""
    aligner = aligner_for(spec)
    items = {key: item[0][item[1]] if isinstance(item, tuple) else item for key, item in images.items()}
    return [compare_pair(aligner, items[p.map_image.key], items[p.live_image.key], dataset_name, p) for p in pairs]


class WorkList(Sequence[tuple[str, str, Pair]]):
    """The run's ``(spec, data set name, pair)`` in the order to run, held as indices into each
    data set's pairs: a data set that makes its pairs when asked for is never held whole."""

    def __init__(self) -> None:
        self._parts: list[tuple[str, str, Sequence[Pair], np.ndarray]] = []
        self._ends: list[int] = []

    def add(self, spec: str, dataset: str, pairs: Sequence[Pair], indices: np.ndarray) -> None:
        if len(indices):
            self._parts.append((spec, dataset, pairs, np.asarray(indices, dtype=np.int64)))
            self._ends.append(len(self) + len(indices))

    def __len__(self) -> int:
        return self._ends[-1] if self._ends else 0

    def __getitem__(self, index: int) -> tuple[str, str, Pair]:  # type: ignore[override]
        if not 0 <= index < len(self):
            raise IndexError(index)
        part = bisect_right(self._ends, index)
        spec, dataset, pairs, indices = self._parts[part]
        return spec, dataset, pairs[int(indices[index - (self._ends[part - 1] if part else 0)])]

    def __iter__(self) -> Iterator[tuple[str, str, Pair]]:
        for spec, dataset, pairs, indices in self._parts:
            for i in indices.tolist():
                yield spec, dataset, pairs[i]


@dataclass
class GraphStats:
    images_prepared: int = 0
    images_from_disk: int = 0
    image_failures: int = 0
    memory_peak_bytes: int = 0  # of the in-memory cache of prepared images
    memory_evictions: int = 0


@dataclass
class _Chunk:
    """Pairs of one method and one data set compared in one task, and the images they need."""

    spec: str
    dataset: str
    pairs: list[Pair]
    keys: set[tuple[str, str]]
    indices: list[int]  # the pairs' places in the run's order


def graph_rows(
    todo: Sequence[tuple[str, str, Pair]],
    executor: Executor,
    memory: MemoryCache,
    cache_dir: str | Path | None = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    stats: GraphStats | None = None,
    block_pairs: int = BLOCK_PAIRS,
    lookahead_blocks: int = LOOKAHEAD_BLOCKS,
) -> Iterator[dict[str, Any]]:
    """Rows of ``todo`` (``(spec, dataset name, pair)``, in the order to run), as tasks finish.

    ``memory`` holds prepared images keyed by ``(spec, image key)``; it is shared by the
    data sets of a run, so two protocols over the same images prepare each image once.

    The graph runs as a data flow, not block by block: up to ``lookahead_blocks`` blocks are
    open at once, and a comparison is submitted as soon as its own images are prepared. A
    barrier per block would leave workers idle while the block's slowest image finishes,
    which cost a quarter of a two-worker run with SIFT.
    """
    stats = stats or GraphStats()
    disk = str(cache_dir) if cache_dir else None
    remote = executor.keeps_results
    blocks = [range(i, min(i + block_pairs, len(todo))) for i in range(0, len(todo), block_pairs)]
    chunk_size = max(1, min(CHUNK_PAIRS, block_pairs // max(1, 2 * executor.workers)))
    finished: queue.SimpleQueue = queue.SimpleQueue()  # futures, as they finish (any thread)
    kinds: dict[Any, tuple[str, Any]] = {}  # future -> ("prepare", keys) | ("describe", (keys, batch)) | ("compare", chunk)
    calls: dict[Any, tuple[Any, tuple[Any, ...], bool]] = {}  # future -> (fn, args, ran alone): to run it again
    pending: set[tuple[str, str]] = set()  # keys being prepared
    # Prepared images a waiting comparison needs, held here (not only in the bounded cache,
    # which may evict them) until the last comparison needing them is submitted.
    held: dict[tuple[str, str], ImageResult] = {}
    needed_by = Counter[tuple[str, str]]()
    waiting: list[_Chunk] = []
    # The last use of each image in the run: an image no later pair needs leaves the cache at
    # once, so a run whose images are all distinct (known-shift pairs) holds a few blocks, not
    # the bound. From 64-bit hashes of (spec, key), a few MB at 100,000 pairs where a Counter
    # of the key strings held ~40 MB; a collision could only drop an image early (it is then
    # prepared again) or leave it to the bound.
    hashes = np.fromiter(
        (hash((spec, ref.key)) for spec, _, pair in todo for ref in (pair.map_image, pair.live_image)),
        dtype=np.int64,
        count=2 * len(todo),
    )
    _, last_from_end = np.unique(hashes[::-1], return_index=True)
    is_last = np.zeros(len(hashes), dtype=bool)
    is_last[len(hashes) - 1 - last_from_end] = True
    del hashes, last_from_end
    next_block, open_pairs = 0, 0

    retries = _Retries(restartable=getattr(executor, "restartable", False))

    def submit(kind: str, payload: Any, fn: Any, *args: Any, alone: bool = False) -> Any:
        future = executor.submit(fn, *args)
        kinds[future] = (kind, payload)
        calls[future] = (fn, args, alone)
        executor.when_done(future, finished.put)
        return future

    def open_block(block: range) -> None:
        wanted: dict[tuple[str, str], ImageRef] = {}
        for start in range(block.start, block.stop, chunk_size):
            # A chunk holds one method and one data set, so a worker builds one aligner for it.
            groups: dict[tuple[str, str], list[int]] = {}
            for index in range(start, min(start + chunk_size, block.stop)):
                spec, name, _ = todo[index]
                groups.setdefault((spec, name), []).append(index)
            for (spec, name), indices in groups.items():
                pairs = [todo[i][2] for i in indices]
                refs = {(spec, ref.key): ref for p in pairs for ref in (p.map_image, p.live_image)}
                for key, ref in refs.items():
                    needed_by[key] += 1
                    if key in held or key in pending or key in wanted:
                        continue
                    cached = memory.get(key) if key in memory else None
                    if cached is not None:
                        held[key] = cached
                    else:
                        wanted[key] = ref
                waiting.append(_Chunk(spec, name, pairs, set(refs), indices))
        keys = list(wanted)
        per_task = max(1, -(-len(keys) // (2 * executor.workers)))  # ~2 tasks per worker and block
        for start in range(0, len(keys), per_task):
            by_spec: dict[str, list[tuple[str, str]]] = {}
            for key in keys[start : start + per_task]:
                by_spec.setdefault(key[0], []).append(key)
            for spec, spec_keys in by_spec.items():
                args = (spec, [wanted[k] for k in spec_keys], disk, max_pixels)
                if remote:
                    # The batch stays on its worker. Its comparisons are submitted at once with its
                    # future (the cluster runs them when it is ready, near its data, with no round
                    # trip through the driver); the driver learns sizes and failures from describe_batch.
                    batch = executor.submit(prepare_batch_task, *args)
                    for index, key in enumerate(spec_keys):
                        held[key] = RemoteImage(batch, index, 0)  # its size comes with its description
                        memory.put(key, held[key])
                    submit("describe", (spec_keys, batch), describe_batch, batch)
                else:
                    pending.update(spec_keys)
                    submit("prepare", spec_keys, prepare_batch_task, *args)

    def submit_ready() -> None:
        if retries.active:  # tasks whose worker died run one at a time first, alone in the pool
            return
        still = []
        for chunk in waiting:
            if not all(key in held for key in chunk.keys):
                still.append(chunk)
                continue
            images = {
                key[1]: (held[key].batch, held[key].index) if isinstance(held[key], RemoteImage) else held[key]
                for key in chunk.keys
            }
            submit("compare", chunk, compare_task, chunk.spec, chunk.dataset, chunk.pairs, images)
            for key in chunk.keys:
                needed_by[key] -= 1
                if needed_by[key] == 0:
                    del needed_by[key], held[key]
            for index, pair in zip(chunk.indices, chunk.pairs):
                for side, ref in enumerate((pair.map_image, pair.live_image)):
                    if is_last[2 * index + side]:
                        memory.discard((chunk.spec, ref.key))
        waiting[:] = still

    def count(item: ImageResult) -> None:
        if isinstance(item, FailedImage):
            stats.image_failures += 1
        elif item.source == "disk":
            stats.images_from_disk += 1
        else:
            stats.images_prepared += 1

    def record_prepared(keys: list[tuple[str, str]], items: list[ImageResult]) -> None:
        for key, item in zip(keys, items):
            pending.discard(key)
            count(item)
            memory.put(key, item)
            if needed_by[key] > 0:
                held[key] = item
        stats.memory_peak_bytes, stats.memory_evictions = memory.stats.peak_bytes, memory.stats.evictions

    def record_described(keys: list[tuple[str, str]], batch: Any, described: list[tuple[ImageResult, int]]) -> None:
        for index, (key, (item, size)) in enumerate(zip(keys, described)):
            count(item)
            if key in memory:  # now with the bytes it holds on its worker (a failure: the failure itself)
                memory.put(key, item if isinstance(item, FailedImage) else RemoteImage(batch, index, size))
        stats.memory_peak_bytes, stats.memory_evictions = memory.stats.peak_bytes, memory.stats.evictions

    def after_worker_death(kind: str, payload: Any, call: tuple[Any, tuple[Any, ...], bool], error: BaseException) -> list[Any]:
        """Queue a task whose worker process died to run again alone (split into single images
        or pairs), or, when it already ran alone, record it failed; returns rows to yield."""
        if retries.restartable and not call[2]:
            retries.queue(kind, payload, call[:2])
            return []
        if kind == "prepare":
            record_prepared(payload, [FailedImage("error", worker_death_reason(ref.path, error)) for ref in call[1][1]])
            submit_ready()
            return []
        if kind == "describe":
            record_described(
                payload[0], payload[1], [(FailedImage("error", worker_death_reason(None, error)), 0)] * len(payload[0])
            )
            return []
        return [worker_death_row(payload.dataset, payload.spec, pair, error) for pair in payload.pairs]

    while next_block < len(blocks) or kinds or retries.active:
        while not retries.active and next_block < len(blocks) and open_pairs < lookahead_blocks * block_pairs:
            open_block(blocks[next_block])
            open_pairs += len(blocks[next_block])
            next_block += 1
            submit_ready()  # images already in memory
        if retries.waiting and retries.in_flight is None:
            kind, payload, (fn, args) = retries.waiting.popleft()
            retries.in_flight = submit(kind, payload, fn, *args, alone=True)
        if not kinds:  # a comparison waits for an image nobody prepares: a bug here, not a hang
            raise RuntimeError(f"evaluation graph stalled with {len(waiting)} comparisons waiting")
        future = finished.get()
        kind, payload = kinds.pop(future)
        call = calls.pop(future)
        if future is retries.in_flight:
            retries.in_flight = None
        error = future.exception()
        if error is not None and worker_died(error):
            rows = after_worker_death(kind, payload, call, error)
            open_pairs -= len(rows)  # pairs queued to run again stay open
            yield from rows
            if not retries.active:
                submit_ready()
            continue
        if kind == "prepare":
            record_prepared(payload, future.result())
            submit_ready()
        elif kind == "describe":
            record_described(*payload, future.result())
        else:
            rows = future.result()
            open_pairs -= len(payload.pairs)
            yield from rows


def worker_died(error: BaseException) -> bool:
    """Whether a task failed because its worker process died (the OOM killer, a crash in C
    code), not because of what it computed: the pool's BrokenProcessPool, Dask's KilledWorker."""
    from concurrent.futures.process import BrokenProcessPool

    return isinstance(error, BrokenProcessPool) or type(error).__name__ == "KilledWorker"


def worker_death_reason(path: Path | None, error: BaseException) -> str:
    where = f"{path}: " if path is not None else ""
    return (
        f"{where}the worker process died (killed, e.g. by the OOM killer, or crashed), also when this ran again "
        f"alone ({type(error).__name__}); re-run to retry"
    )


def worker_death_row(dataset_name: str, spec: str, pair: Pair, error: BaseException) -> dict[str, Any]:
    """The row of a pair whose comparison killed its worker twice: an input/worker error,
    kept out of the statistics and retried by the next run, like any input error."""
    row = pair_row(dataset_name, spec, pair)
    row.update(status="error", reason=worker_death_reason(pair.live_image.path, error), finished_at=time.time())
    return row


class _Retries:
    """Tasks of a process pool whose worker died, run again one at a time, each alone in the
    (restarted) pool, as Dask re-runs the tasks of a killed worker: a task that kills its
    worker again while alone is the culprit and is recorded as failed; the others just ran
    late. A batch is split into single images and a chunk into single pairs, so only the
    image or pair at fault is recorded."""

    def __init__(self, restartable: bool):
        self.restartable = restartable
        self.waiting: deque[tuple[str, Any, tuple[Any, tuple[Any, ...]]]] = deque()
        self.in_flight: Any = None

    @property
    def active(self) -> bool:
        return bool(self.waiting) or self.in_flight is not None

    def queue(self, kind: str, payload: Any, call: tuple[Any, tuple[Any, ...]]) -> None:
        fn, args = call
        if kind == "prepare":  # (spec, refs, cache_dir, max_pixels): one image each
            spec, refs, *rest = args
            for key, ref in zip(payload, refs, strict=True):
                self.waiting.append((kind, [key], (fn, (spec, [ref], *rest))))
        elif kind == "compare":  # (spec, dataset, pairs, images): one pair each
            spec, dataset, pairs, images = args
            for pair, index in zip(pairs, payload.indices, strict=True):
                keys = {(spec, ref.key) for ref in (pair.map_image, pair.live_image)}
                single = _Chunk(spec, dataset, [pair], keys, [index])
                mine = {key[1]: images[key[1]] for key in keys}
                self.waiting.append((kind, single, (fn, (spec, dataset, [pair], mine))))
        else:
            self.waiting.append((kind, payload, call))


def register_aligners(aligners: dict[str, Aligner]) -> None:
    """Let this process's tasks use the driver's own aligner objects (a serial run builds none)."""
    _ALIGNERS.update(aligners)
