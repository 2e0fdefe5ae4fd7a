"""How an evaluation runs: where, with how many workers and threads, which caches.

None of these change a result (serial, pool and Dask runs give the same rows, see
``tests/test_executors.py``); they change how fast a run is and how much memory it holds.
What is evaluated (data sets, methods, conditions) is the experiment
(:class:`tralign.evaluation.experiment.Experiment`), not this.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

# defined in the image layer, where the loaders read it too; evaluate's options default to it
from tralign.images.io import DEFAULT_MAX_PIXELS as DEFAULT_MAX_PIXELS

#: Default bound of the in-memory cache of prepared images: fits next to a run on an 8 GB laptop.
DEFAULT_MEMORY_BYTES = 1 << 30

#: pairs per block of the task graph, per comparison task, and blocks open at once
BLOCK_PAIRS = 32
CHUNK_PAIRS = 8
LOOKAHEAD_BLOCKS = 2


@dataclass(frozen=True)
class ExecutionOptions:
    """Every setting of how :func:`tralign.evaluation.runner.evaluate` runs.

    ``jobs > 1`` runs the graph on that many worker processes, ``dask`` (a scheduler address,
    or ``"local"``: a local cluster of ``jobs`` workers) on a Dask cluster; ``threads`` is
    OpenCV's / torch's threads per worker (1 keeps timings comparable). Prepared images stay
    in memory up to ``memory_bytes`` and, with ``cache_dir``, on disk for later runs. Images
    above ``max_pixels`` are refused as bad input (``None``: no limit). Results are written at
    least every ``flush_seconds`` (a kill loses at most that much). ``block_pairs``,
    ``chunk_pairs`` and ``lookahead_blocks`` shape the task graph
    (:mod:`tralign.evaluation.graph`).
    """

    jobs: int = 1
    threads: int = 1
    dask: str | None = None
    cache_dir: str | Path | None = None
    memory_bytes: int = DEFAULT_MEMORY_BYTES
    max_pixels: int | None = DEFAULT_MAX_PIXELS
    flush_seconds: float = 2.0
    block_pairs: int = BLOCK_PAIRS
    chunk_pairs: int = CHUNK_PAIRS
    lookahead_blocks: int = LOOKAHEAD_BLOCKS

    def with_settings(self, **settings: Any) -> ExecutionOptions:
        """These options with some settings replaced; an unknown name is a TypeError naming it."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise TypeError(f"unknown execution setting(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return replace(self, **settings) if settings else self
