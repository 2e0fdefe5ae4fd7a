"""An evaluation as a two-stage task graph: prepare each image once, then compare pairs.

The work list (:mod:`tralign.evaluation.worklist`) is taken in blocks of ``block_pairs``.
Opening a block submits the preparation of its images that are not in the driver's bounded
memory cache (in parallel over images, :func:`~tralign.evaluation.tasks.prepare_batch`);
a chunk of the block's pairs is compared (:func:`~tralign.evaluation.tasks.compare_chunk`)
as soon as its own images are prepared. Up to ``lookahead_blocks`` blocks are open at once,
so the workers do not wait at block boundaries. Memory is bounded by the cache plus the open
blocks, not by the number of pairs, and an image leaves the cache as soon as no later pair
of the run needs it.

:class:`Scheduler` is that data flow; how prepared images reach the comparisons is its
subclasses' part: :class:`LocalScheduler` (serial run, process pool) receives them in the
driver, :class:`~tralign.evaluation.remote.RemoteScheduler` (Dask) leaves them on the workers.
"""

from __future__ import annotations

import queue
from abc import ABC, abstractmethod
from collections import Counter, deque
from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

from tralign.evaluation.cache import MemoryCache, nbytes
from tralign.evaluation.executors import Executor
from tralign.evaluation.options import ExecutionOptions
from tralign.evaluation.rows import ResultRow
from tralign.evaluation.tasks import FailedImage, ImageResult, TaskSettings, Workbench, compare_chunk, prepare_batch
from tralign.evaluation.worklist import WorkItem, last_uses
from tralign.types import ImageRef, Pair

#: an image of the graph: (method spec, image key); a method prepares each of its images once
ImageKey = tuple[str, str]
#: how often a driver waiting for its workers calls the scheduler's ``tick``
TICK_SECONDS = 0.5


@dataclass
class GraphStats:
    """What the graph did with images, for the run's report."""

    images_prepared: int = 0
    images_from_disk: int = 0
    image_failures: int = 0
    memory_peak_bytes: int = 0  # of the in-memory cache of prepared images
    memory_evictions: int = 0

    def count(self, item: ImageResult) -> None:
        if isinstance(item, FailedImage):
            self.image_failures += 1
        elif item.source == "disk":
            self.images_from_disk += 1
        else:
            self.images_prepared += 1


@dataclass
class Chunk:
    """Pairs of one method and one data set compared in one task, and the images they need."""

    spec: str
    dataset: str
    pairs: list[Pair]
    images: dict[ImageKey, ImageRef]  # in the order of the pairs, map image first
    indices: list[int]  # the pairs' places in the work list


@dataclass
class Task:
    """A submitted task: ``fn(*args)``, whose result goes to ``handler``.

    ``lost(reason)`` is the result that stands for it when its worker process died (the OOM
    killer, a crash in C code): failed images or input-error rows, never a traceback that ends
    the run. ``parts()`` is the task as tasks of one image or one pair each, to run again one
    by one where the executor can replace a dead worker (:attr:`Executor.restartable`).
    """

    handler: Callable[[Any], list[ResultRow]]
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    lost: Callable[[str], Any] | None = None
    parts: Callable[[], list[Task]] | None = None


class Scheduler(ABC):
    """Runs a work list on an executor as a data flow; :meth:`rows` yields the rows as tasks finish.

    Its memory cache holds prepared images by :data:`ImageKey` up to ``options.memory_bytes``;
    it is shared by the data sets of a run, so two protocols over the same images prepare each
    image once. ``bench`` is what the tasks get as their first argument
    (:func:`~tralign.evaluation.tasks.workbench_of`).
    """

    #: the bytes an entry of the memory cache stands for
    size_of: Callable[[Any], int] = staticmethod(nbytes)

    def __init__(
        self,
        todo: Sequence[WorkItem],
        executor: Executor,
        bench: Workbench | TaskSettings,
        options: ExecutionOptions,
        stats: GraphStats | None = None,
        tick: Callable[[], None] | None = None,
    ):
        self.todo, self.executor, self.bench = todo, executor, bench
        # Called every TICK_SECONDS while the driver waits for its workers: the run's buffered rows
        # are written then, not only when the next row comes, which may be a block of image
        # preparations later (a kill -9 lost rows finished long before). A serial run's workbench
        # ticks between its images instead (Workbench.tick).
        self.tick = tick or (lambda: None)
        self.memory = MemoryCache(options.memory_bytes, size_of=self.size_of)
        self.stats = stats if stats is not None else GraphStats()
        size = options.block_pairs
        self.blocks = [range(i, min(i + size, len(todo))) for i in range(0, len(todo), size)]
        self.max_open_pairs = options.lookahead_blocks * size
        self.chunk_pairs = max(1, min(options.chunk_pairs, size // max(1, 2 * executor.workers)))
        self.is_last = last_uses(todo)
        self.next_block = 0
        self.open_pairs = 0  # pairs of the open blocks not compared yet
        # Each submitted future and what to do with its result; futures as they finish (any thread).
        self.handlers: dict[Any, Callable[[Any], list[ResultRow]]] = {}
        self.finished: queue.SimpleQueue[Any] = queue.SimpleQueue()
        # Prepared images a waiting comparison needs, held here (not only in the bounded cache,
        # which may evict them) until the last comparison needing them is submitted.
        self.held: dict[ImageKey, Any] = {}
        self.needed_by: Counter[ImageKey] = Counter()
        self.waiting: list[Chunk] = []
        self.tasks: dict[Any, tuple[Task, bool]] = {}  # future -> (its task, whether it ran alone)
        # Tasks whose worker died, to run again one at a time, each alone in the restarted
        # pool (on Dask, after Dask's own re-runs: see RemoteScheduler.compare_part): one that
        # kills its worker again while alone is the culprit and is recorded as failed; the
        # others just ran late.
        self.retries: deque[Task] = deque()
        self.retry_in_flight: Any = None

    def rows(self) -> Generator[ResultRow, None, None]:
        """The rows of the whole work list, in the order their comparisons finish.

        A data flow, not block by block: a barrier per block would leave workers idle while
        the block's slowest image finishes, which cost a quarter of a two-worker run with SIFT.
        """
        while self.next_block < len(self.blocks) or self.handlers or self.retrying:
            while not self.retrying and self.next_block < len(self.blocks) and self.open_pairs < self.max_open_pairs:
                self.open_block(self.blocks[self.next_block])
                self.next_block += 1
                self.submit_ready()  # images already in memory
            if self.retries and self.retry_in_flight is None:
                self.retry_in_flight = self.submit_task(self.retries.popleft(), alone=True)
            if not self.handlers:  # a comparison waits for an image nobody prepares: a bug here, not a hang
                raise RuntimeError(f"evaluation graph stalled with {len(self.waiting)} comparisons waiting")
            future = self.next_finished()
            handler = self.handlers.pop(future)
            task, alone = self.tasks.pop(future)
            if future is self.retry_in_flight:
                self.retry_in_flight = None
            error = future.exception()
            if error is not None and worker_died(error) and task.lost is not None:
                yield from self.after_worker_death(task, alone, error)
            else:
                yield from handler(future.result())
            if alone and not self.retrying:
                self.submit_ready()  # what waited for the retries

    def next_finished(self) -> Any:
        """The next finished future, calling :attr:`tick` while none is."""
        while True:
            try:
                return self.finished.get(timeout=TICK_SECONDS)
            except queue.Empty:
                self.tick()

    @property
    def retrying(self) -> bool:
        return bool(self.retries) or self.retry_in_flight is not None

    def after_worker_death(self, task: Task, alone: bool, error: BaseException) -> list[ResultRow]:
        """Queue a task whose worker died to run again (by parts, each alone), or where it ran
        alone already, or cannot run again, hand its handler what stands for it (``lost``)."""
        if self.executor.restartable and not alone:
            self.retries.extend(task.parts() if task.parts is not None else [task])
            return []
        assert task.lost is not None
        return task.handler(task.lost(worker_death_reason(error)))

    def submit(
        self,
        handler: Callable[[Any], list[ResultRow]],
        fn: Callable[..., Any],
        *args: Any,
        lost: Callable[[str], Any] | None = None,
        parts: Callable[[], list[Task]] | None = None,
    ) -> None:
        """Submit ``fn(*args)``; ``handler`` gets its result when the main loop takes it (see
        :class:`Task` for ``lost`` and ``parts``)."""
        self.submit_task(Task(handler, fn, args, lost, parts))

    def submit_task(self, task: Task, alone: bool = False) -> Any:
        future = self.executor.submit(task.fn, *task.args)
        self.handlers[future] = task.handler
        self.tasks[future] = (task, alone)
        self.executor.when_done(future, self.finished.put)
        return future

    def open_block(self, block: range) -> None:
        """Queue the block's comparisons and submit the preparation of the images they lack."""
        self.open_pairs += len(block)
        wanted: dict[ImageKey, ImageRef] = {}
        for chunk in self.chunks(block):
            for key, ref in chunk.images.items():
                self.needed_by[key] += 1
                if key in wanted or self.on_its_way(key):
                    continue
                cached = self.memory.get(key) if key in self.memory else None
                if cached is not None:
                    self.held[key] = cached
                else:
                    wanted[key] = ref
            self.waiting.append(chunk)
        keys = list(wanted)
        per_task = max(1, -(-len(keys) // (2 * self.executor.workers)))  # ~2 tasks per worker and block
        for start in range(0, len(keys), per_task):
            by_spec: dict[str, list[ImageKey]] = {}
            for key in keys[start : start + per_task]:
                by_spec.setdefault(key[0], []).append(key)
            for spec, spec_keys in by_spec.items():
                self.submit_prepare(spec, spec_keys, [wanted[k] for k in spec_keys])

    def chunks(self, block: range) -> Iterator[Chunk]:
        """The block's pairs in chunks of ``chunk_pairs``, each split by method and data set, so
        that a worker builds one aligner for a chunk."""
        for start in range(block.start, block.stop, self.chunk_pairs):
            groups: dict[tuple[str, str], list[int]] = {}
            for index in range(start, min(start + self.chunk_pairs, block.stop)):
                spec, name, _ = self.todo[index]
                groups.setdefault((spec, name), []).append(index)
            for (spec, name), indices in groups.items():
                pairs = [self.todo[i][2] for i in indices]
                images = {(spec, ref.key): ref for p in pairs for ref in (p.map_image, p.live_image)}
                yield Chunk(spec, name, pairs, images, indices)

    def submit_ready(self) -> None:
        """Submit every waiting comparison whose images are all at hand (none while tasks whose
        worker died run again: each runs alone)."""
        if self.retrying:
            return
        still = []
        for chunk in self.waiting:
            if not all(key in self.held for key in chunk.images):
                still.append(chunk)
                continue
            images = {key[1]: self.task_argument(self.held[key]) for key in chunk.images}
            self.submit_task(self.compare_task(chunk, images))
            for key in chunk.images:
                self.needed_by[key] -= 1
                if self.needed_by[key] == 0:
                    del self.needed_by[key], self.held[key]
            for index, pair in zip(chunk.indices, chunk.pairs, strict=True):
                for side, ref in enumerate((pair.map_image, pair.live_image)):
                    if self.is_last[2 * index + side]:
                        self.memory.discard((chunk.spec, ref.key))
        self.waiting = still

    def compare_task(self, chunk: Chunk, images: dict[str, Any]) -> Task:
        """The comparison of ``chunk``; its parts compare one pair each (:meth:`compare_part`)."""

        def parts() -> list[Task]:
            singles = []
            for pair, index in zip(chunk.pairs, chunk.indices, strict=True):
                keys = {(chunk.spec, ref.key): ref for ref in (pair.map_image, pair.live_image)}
                single = Chunk(chunk.spec, chunk.dataset, [pair], keys, [index])
                singles.append(self.compare_part(single, {key[1]: images[key[1]] for key in keys}))
            return singles

        args = (self.bench, chunk.spec, chunk.dataset, chunk.pairs, images)
        # a chunk of one pair has its part too: on Dask that prepares the pair's images again
        return Task(partial(self.on_compared, chunk), compare_chunk, args, partial(lost_rows, chunk), parts)

    def compare_part(self, chunk: Chunk, images: dict[str, Any]) -> Task:
        """The comparison of one pair of a chunk whose worker died, to run again alone."""
        return self.compare_task(chunk, images)

    def on_compared(self, chunk: Chunk, rows: list[ResultRow]) -> list[ResultRow]:
        self.open_pairs -= len(chunk.pairs)
        return rows

    def note_memory(self) -> None:
        self.stats.memory_peak_bytes, self.stats.memory_evictions = self.memory.stats.peak_bytes, self.memory.stats.evictions

    @abstractmethod
    def on_its_way(self, key: ImageKey) -> bool:
        """Whether the image is at hand or being prepared (so that it is not submitted again)."""

    @abstractmethod
    def submit_prepare(self, spec: str, keys: list[ImageKey], refs: list[ImageRef]) -> None:
        """Submit the preparation of ``refs`` (with ``keys``) by method ``spec``."""

    @abstractmethod
    def task_argument(self, held: Any) -> Any:
        """What a comparison task is given for a held image."""


class LocalScheduler(Scheduler):
    """Prepared images come back to the driver (serial run, process pool), which hands them to
    the comparisons and keeps them in its memory cache."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.pending: set[ImageKey] = set()  # images being prepared

    def on_its_way(self, key: ImageKey) -> bool:
        return key in self.held or key in self.pending

    def submit_prepare(self, spec: str, keys: list[ImageKey], refs: list[ImageRef]) -> None:
        self.pending.update(keys)
        self.submit_task(self.prepare_task(spec, keys, refs))

    def prepare_task(self, spec: str, keys: list[ImageKey], refs: list[ImageRef]) -> Task:
        """The preparation of ``refs``; its parts prepare one image each."""

        def lost(reason: str) -> list[ImageResult]:
            return [FailedImage("error", f"{ref.path}: {reason}") for ref in refs]

        def parts() -> list[Task]:
            return [self.prepare_task(spec, [key], [ref]) for key, ref in zip(keys, refs, strict=True)]

        args = (self.bench, spec, refs)
        return Task(partial(self.on_prepared, keys), prepare_batch, args, lost, parts if len(refs) > 1 else None)

    def on_prepared(self, keys: list[ImageKey], items: list[ImageResult]) -> list[ResultRow]:
        for key, item in zip(keys, items, strict=True):
            self.pending.discard(key)
            self.stats.count(item)
            self.memory.put(key, item)
            if self.needed_by[key] > 0:
                self.held[key] = item
        self.note_memory()
        self.submit_ready()
        return []

    def task_argument(self, held: Any) -> Any:
        return held


def lost_rows(chunk: Chunk, reason: str) -> list[ResultRow]:
    """The rows that stand for the pairs of ``chunk`` when their worker died."""
    return [ResultRow.of(chunk.dataset, chunk.spec, p).failed("error", f"{p.live_image.path}: {reason}") for p in chunk.pairs]


def worker_died(error: BaseException) -> bool:
    """Whether a task failed because its worker process died (the OOM killer, a crash in C
    code), not because of what it computed: the pool's BrokenProcessPool, Dask's KilledWorker."""
    from concurrent.futures.process import BrokenProcessPool

    return isinstance(error, BrokenProcessPool) or type(error).__name__ == "KilledWorker"


def worker_death_reason(error: BaseException) -> str:
    return (
        "the worker process died (killed, e.g. by the OOM killer, or crashed), also when this ran again alone "
        f"({type(error).__name__}); re-run to retry"
    )
