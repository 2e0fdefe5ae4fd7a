"""The task graph on an executor that keeps results where they were computed (Dask).

The driver receives only a description of each prepared image (its size, or why it failed)
and passes the image's future to the comparisons, so features go from worker to worker,
never through the driver. The data flow itself is :class:`tralign.evaluation.graph.Scheduler`'s.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import partial
from typing import Any

from tralign.evaluation.cache import nbytes
from tralign.evaluation.graph import Chunk, ImageKey, Scheduler, Task, lost_rows
from tralign.evaluation.rows import ResultRow
from tralign.evaluation.tasks import FailedImage, ImageResult, PreparedImage, prepare_and_compare, prepare_batch
from tralign.types import ImageRef


@dataclass(frozen=True)
class RemoteImage:
    """A prepared image that stays on the worker that prepared it: item ``index`` of the batch
    behind ``batch`` (a future). Comparisons receive the future, so the features travel from
    worker to worker and never through the driver; ``nbytes`` is what the worker holds."""

    batch: Any
    index: int
    nbytes: int


def describe_batch(items: list[ImageResult]) -> list[tuple[ImageResult, int]]:
    """What the driver needs to know of prepared images without receiving them: each one
    without its value (failures as they are), and the bytes its value holds."""
    return [(replace(item, value=None), nbytes(item.value)) if isinstance(item, PreparedImage) else (item, 0) for item in items]


def held_bytes(item: Any) -> int:
    """Bytes an entry of the driver's memory cache stands for (on a worker, for a remote image)."""
    return item.nbytes if isinstance(item, RemoteImage) else nbytes(item)


class RemoteScheduler(Scheduler):
    """Prepared images stay on the Dask workers; the driver's memory cache holds their futures."""

    size_of = staticmethod(held_bytes)

    def on_its_way(self, key: ImageKey) -> bool:
        return key in self.held  # held from the moment its batch is submitted

    def submit_prepare(self, spec: str, keys: list[ImageKey], refs: list[ImageRef]) -> None:
        # The batch stays on its worker. Its comparisons are submitted at once with its future
        # (the cluster runs them when it is ready, near its data, with no round trip through
        # the driver); the driver learns sizes and failures from describe_batch.
        batch = self.executor.submit(prepare_batch, self.bench, spec, refs)
        for index, key in enumerate(keys):
            self.held[key] = RemoteImage(batch, index, 0)  # its size comes with its description
            self.memory.put(key, self.held[key])
        self.submit(partial(self.on_described, keys, batch), describe_batch, batch, lost=lambda reason: None)

    def on_described(self, keys: list[ImageKey], batch: Any, described: list[tuple[ImageResult, int]] | None) -> list[ResultRow]:
        if described is None:  # its worker died (KilledWorker): not failures of these images, which
            for key in keys:  # a later block prepares again; this block's comparisons run again by pairs
                self.memory.discard(key)
            return []
        for index, (key, (item, size)) in enumerate(zip(keys, described, strict=True)):
            self.stats.count(item)
            if key in self.memory:  # now with the bytes it holds on its worker (a failure: the failure itself)
                self.memory.put(key, item if isinstance(item, FailedImage) else RemoteImage(batch, index, size))
        self.note_memory()
        return []

    def compare_part(self, chunk: Chunk, images: dict[str, Any]) -> Task:
        # The batches the chunk's images came from may have died with their worker: the pair
        # prepares its own images, so that only a pair whose images kill a worker fails.
        args = (self.bench, chunk.spec, chunk.dataset, chunk.pairs)
        return Task(partial(self.on_compared, chunk), prepare_and_compare, args, partial(lost_rows, chunk))

    def task_argument(self, held: Any) -> Any:
        # Dask puts the batch in place of the future inside the tuple: compare_chunk picks the item.
        return (held.batch, held.index) if isinstance(held, RemoteImage) else held
