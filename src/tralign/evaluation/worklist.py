"""What a run has left to do, in the order to do it: ``(method spec, data set name, pair)``.

Pairs of a data set come in :func:`locality_indices` order (the pairs that share images
together), so that the bounded memory cache of prepared images sees each image while its
pairs run and then never again; pairs already finished in the run folder are left out.
"""

from __future__ import annotations

from array import array
from bisect import bisect_right
from collections.abc import Callable, Collection, Hashable, Iterator, Sequence
from typing import Any

import numpy as np

from tralign.datasets import Dataset
from tralign.types import Pair

#: one unit of work: (method spec, data set name, pair)
WorkItem = tuple[str, str, Pair]


class WorkList(Sequence[WorkItem]):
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

    def __getitem__(self, index: int) -> WorkItem:  # type: ignore[override]  # no slices: one item at a time
        if not 0 <= index < len(self):
            raise IndexError(index)
        part = bisect_right(self._ends, index)
        spec, dataset, pairs, indices = self._parts[part]
        return spec, dataset, pairs[int(indices[index - (self._ends[part - 1] if part else 0)])]

    def __iter__(self) -> Iterator[WorkItem]:
        for spec, dataset, pairs, indices in self._parts:
            for i in indices.tolist():
                yield spec, dataset, pairs[i]


def make_worklist(
    datasets: Sequence[Dataset], specs: Collection[str], finished: Collection[tuple[str, str, str]]
) -> tuple[WorkList, int]:
    """Every method on every data set, method by method, each data set's pairs in locality
    order, without the pairs in ``finished`` (``(dataset, spec, pair id)``); and how many
    pairs were left out as finished."""
    todo, skipped = WorkList(), 0
    orders = [locality_indices(ds.pairs, key=lambda p: (p.map_image, p.live_image)) for ds in datasets]
    for spec in specs:
        for ds, order in zip(datasets, orders, strict=True):
            if finished:
                done = np.fromiter(
                    ((ds.name, spec, ds.pairs[i].id) in finished for i in order.tolist()), dtype=bool, count=len(order)
                )
                skipped += int(done.sum())
                todo.add(spec, ds.name, ds.pairs, order[~done])
            else:
                todo.add(spec, ds.name, ds.pairs, order)
    return todo, skipped


def last_uses(todo: Sequence[WorkItem]) -> np.ndarray:
    """``out[2 * i + side]``: whether item ``i``'s map (side 0) or live (side 1) image is used
    for the last time in the run.

    An image no later pair needs can leave the memory cache at once, so a run whose images
    are all distinct (known-shift pairs) holds a few blocks, not the bound. From 64-bit hashes
    of ``(spec, image key)``, a few MB at 100,000 pairs where a Counter of the key strings held
    ~40 MB; a collision could only drop an image early (it is then prepared again) or leave it
    to the bound.
    """
    hashes = np.fromiter(
        (hash((spec, ref.key)) for spec, _, pair in todo for ref in (pair.map_image, pair.live_image)),
        dtype=np.int64,
        count=2 * len(todo),
    )
    _, last_from_end = np.unique(hashes[::-1], return_index=True)
    is_last = np.zeros(len(hashes), dtype=bool)
    is_last[len(hashes) - 1 - last_from_end] = True
    return is_last


def locality_indices(pairs: Sequence[Any], key: Callable[[Any], tuple[Hashable, Hashable]]) -> np.ndarray:
    """Indices into ``pairs`` in an order where pairs sharing images are adjacent.

    Pairs are grouped by connected component of the image graph (images are nodes, given by
    ``key(pair) = (map node, live node)``; pairs are edges): all pairs of one place in an
    all-pairs protocol come together, so a bounded cache sees each image while its pairs run
    and then never again. Components come in the order of their first pair, and pairs keep
    their order within a component; the order does not change results. Nodes are known by
    their 64-bit hashes from the start, so 100,000 pairs cost a few MB here and no pair is
    held (a generated data set makes each pair as it is read); a hash collision could only
    join two components, which changes the order, never a result.
    """
    n = len(pairs)
    hashes = np.empty(2 * n, dtype=np.int64)
    for i in range(n):
        a, b = key(pairs[i])
        hashes[2 * i], hashes[2 * i + 1] = hash(a), hash(b)
    ends = np.unique(hashes, return_inverse=True)[1].reshape(n, 2) if n else np.empty((0, 2), dtype=np.int64)
    del hashes
    parent = array("q", range(int(ends.max()) + 1 if n else 0))  # 8 bytes a node, not a list of ints

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for start in range(0, n, 4096):  # in slices: the whole table as Python ints would be ~15 MB at 100,000 pairs
        for a, b in ends[start : start + 4096].tolist():
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)
    roots = np.fromiter((find(a) for a in ends[:, 0]), dtype=np.int64, count=n)
    index = np.arange(n)
    first = np.full(len(parent), n, dtype=np.int64)
    np.minimum.at(first, roots, index)
    return np.lexsort((index, first[roots]))
