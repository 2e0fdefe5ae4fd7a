"""Run a method on a track: each pair against every view its map holds, chained and fused (issue 22).

The method is wrapped in :class:`~tralign.methods.experience.ExperienceAligner` (``multi``;
a ``multi:...`` spec is used as given) and its rows are labelled ``SPEC [TRACK]``, so they sit
next to the single-pair rows of ``SPEC`` in every table and paired test, never pooled with them.

**multi-experience** (places x sessions; sessions in time order). For the pair (taught A,
live B) at one place the map holds A (offset 0) and every session j recorded before B, j != A,
with its offset ``o_A(j)``. ``o_A(j)`` is the estimate the same aligner made for session j's
image (as recorded, clean) against the map of A *as it was when j was recorded*: A and the
sessions i before j (i != A) with their offsets ``o_A(i)``. So offsets are built in time
order, as a robot builds its map, from tralign's own estimates; a session whose estimate was
"no estimate" never joins the map. Sessions recorded before A join in the same order (a robot
that kept its earlier traversals when it was taught again at A); every offset uses only images
recorded before B, so the track is causal.

**multi-experience-all** (labelled upper bound): the map holds every session but B, with
offsets built by the same rule from all sessions but B (``o_A`` without B).

**sequence**: the map of a pair holds its map image and the map images within +-k places of
the same traversal, each with ``neighbour_weight ** steps`` as its base weight and, with
``neighbour_offsets=aligned`` (default), its offset ``x_neighbour - x_taught`` estimated by
aligning it against the taught image (map against map, as a robot can when it is taught).

With ``multi``'s ``select=M`` every map above (and every map that builds an offset) keeps its
taught view and the ``M`` experiences chosen by the aligner (``ExperienceAligner.selected``).

In every track an image byte-identical to the live image is never a view. Ground truth is
never read: the aligner sees images and offsets only, and ``gt`` enters each row after its
estimate (tests/test_tracks.py replaces it by NaN and checks identical estimates).

Costs per row: ``prepare_map_ms`` is the preparation of every view (once per place on a robot),
``prepare_live_ms`` the live image's, ``compare_ms`` every view's comparison plus the fusion:
a live frame costs ``prepare_live_ms + compare_ms``. Building the offsets is map building and is
not charged. Pairs run group by group (a place, a traversal) in this process, each image
prepared once per group (and shared through ``--cache`` with single-pair runs of the method).
"""

from __future__ import annotations

import time
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from typing import Any

from tralign.datasets import Dataset
from tralign.datasets.tracks import Group, Track, file_digest
from tralign.evaluation.cache import DiskCache
from tralign.evaluation.graph import GraphStats
from tralign.evaluation.options import DEFAULT_MAX_PIXELS
from tralign.evaluation.rows import ResultRow
from tralign.evaluation.tasks import FailedImage, ImageResult, PreparedImage, finite_estimate, prepare_image
from tralign.methods.base import Aligner
from tralign.methods.experience import ExperienceAligner, View
from tralign.types import Estimate, ImageRef, Pair


def track_label(spec: str, track: str) -> str:
    """The method column of a track's rows: ``fuse [multi-experience]``."""
    return f"{spec} [{track}]"


def track_aligner(aligner: Aligner) -> ExperienceAligner:
    """``aligner`` ready for a track: itself if it is ``multi``, else ``multi`` around it (defaults)."""
    return aligner if isinstance(aligner, ExperienceAligner) else ExperienceAligner(inner=aligner)


def track_aligners(datasets: list[Dataset], aligners: dict[str, Aligner]) -> dict[str, ExperienceAligner]:
    """The aligner of every track label the data sets ask for, one per method (built once)."""
    wrapped: dict[str, ExperienceAligner] = {}
    out: dict[str, ExperienceAligner] = {}
    for ds in datasets:
        if ds.track is None:
            continue
        for spec, aligner in aligners.items():
            if spec not in wrapped:
                wrapped[spec] = track_aligner(aligner)
            out[track_label(spec, ds.track.name)] = wrapped[spec]
    return out


@dataclass
class TrackJob:
    """The pairs of one data set left to run on its track with one method."""

    label: str
    dataset: Dataset
    pairs: list[Pair]


def track_jobs(datasets: list[Dataset], specs: list[str], done: Collection[tuple[str, str, str]]) -> tuple[list[TrackJob], int]:
    """The track work of a run and how many of its pairs are already finished in the folder."""
    jobs, skipped = [], 0
    for spec in specs:
        for ds in datasets:
            if ds.track is None:
                continue
            label = track_label(spec, ds.track.name)
            left = [p for p in ds.pairs if (ds.name, label, p.id) not in done]
            skipped += len(ds.pairs) - len(left)
            if left:
                jobs.append(TrackJob(label, ds, left))
    return jobs, skipped


def track_rows(
    jobs: list[TrackJob],
    aligners: dict[str, ExperienceAligner],
    cache_dir: Any = None,
    max_pixels: int | None = DEFAULT_MAX_PIXELS,
    stats: GraphStats | None = None,
) -> Iterator[ResultRow]:
    """One result row per pair of ``jobs``, group after group (images counted in ``stats``)."""
    disk = DiskCache(cache_dir) if cache_dir else None
    for job in jobs:
        track: Track = job.dataset.track
        aligner = aligners[job.label]
        by_group: dict[str, list[Pair]] = {}
        for pair in job.pairs:
            by_group.setdefault(track.group_key(pair), []).append(pair)
        for key, pairs in by_group.items():
            run = GroupRun(aligner, track, track.groups[key], disk, max_pixels, stats)
            for pair in pairs:
                yield run.row(job.dataset.name, job.label, pair)


@dataclass
class _ViewPlan:
    """A view before its comparison: which image, its offset and base weight."""

    ref: ImageRef
    offset: float
    base: float
    kind: str
    label: str


class GroupRun:
    """One group (place or traversal) of a track: images prepared once, comparisons and offsets kept."""

    def __init__(
        self,
        aligner: ExperienceAligner,
        track: Track,
        group: Group,
        disk: DiskCache | None,
        max_pixels: int | None,
        stats: GraphStats | None = None,
    ):
        self.aligner, self.track, self.group = aligner, track, group
        self.disk, self.max_pixels, self.stats = disk, max_pixels, stats or GraphStats()
        self._images: dict[str, ImageResult] = {}
        self._members: dict[tuple[str, str], tuple[list[Estimate], Estimate, float] | FailedImage] = {}
        self._chains: dict[tuple[int, frozenset[int]], dict[int, float | None]] = {}
        self._digests: dict[str, str] = {}
        self._estimates: dict[tuple[Any, str], tuple[Estimate, dict[str, float]]] = {}
        self._thumbs: dict[str, Any] = {}

    # -- images and comparisons -------------------------------------------------------
    def image(self, ref: ImageRef) -> ImageResult:
        if ref.key not in self._images:
            item = self._images[ref.key] = prepare_image(self.aligner.inner, ref, self.disk, self.max_pixels)
            self.stats.count(item)
        return self._images[ref.key]

    def members(self, view: ImageRef, live: ImageRef) -> tuple[list[Estimate], Estimate, float] | FailedImage:
        """The inner method's member estimates of ``x_live - x_view``, its own estimate from them
        (what ``inner.compare`` returns) and what both cost (ms)."""
        key = (view.key, live.key)
        if key not in self._members:
            a, b = self.image(view), self.image(live)
            failed = next((item for item in (a, b) if isinstance(item, FailedImage)), None)
            if failed is not None:
                self._members[key] = failed
            else:
                assert isinstance(a, PreparedImage) and isinstance(b, PreparedImage)
                start = time.perf_counter()
                try:
                    estimates = self.aligner.member_estimates(a.value, b.value)
                    # a non-finite shift is "no estimate" here too, as for a single pair: it must
                    # neither be a row's answer nor an experience's or neighbour's offset
                    single = finite_estimate(self.aligner.view_estimate(estimates))
                except Exception as err:  # a method that raises has failed on this comparison
                    self._members[key] = FailedImage("no-estimate", f"method raised {type(err).__name__}: {err}")
                else:
                    self._members[key] = (estimates, single, (time.perf_counter() - start) * 1000)
        return self._members[key]

    def digest(self, ref: ImageRef) -> str:
        index = self.group.index.get(ref.path)
        if index is not None:
            return self.group.digests[index]
        if str(ref.path) not in self._digests:
            self._digests[str(ref.path)] = file_digest(ref.path)
        return self._digests[str(ref.path)]

    # -- one estimate over views ------------------------------------------------------
    def estimate(self, plans: list[_ViewPlan], live: ImageRef) -> tuple[Estimate, dict[str, float]] | FailedImage:
        """The multi estimate of ``live`` against the views (the first is the taught image)."""
        key = (tuple((p.ref.key, p.offset, p.base) for p in plans), live.key)
        if key in self._estimates:
            return self._estimates[key]
        views, members, singles, map_ms, compare_ms = [], [], [], 0.0, 0.0
        live_digest = self.digest(live)
        # the live image itself (a duplicated file) is never a view: a robot never has it in its map
        plans = [plan for i, plan in enumerate(plans) if i == 0 or self.digest(plan.ref) != live_digest]
        plans, map_ms, compare_ms = self.select(plans, live)
        for i, plan in enumerate(plans):
            result = self.members(plan.ref, live)
            if isinstance(result, FailedImage):
                if i == 0:
                    return result  # the taught image or the live image failed: the pair has failed
                continue  # an experience that cannot be compared is not in the map
            prepared = self.image(plan.ref)
            assert isinstance(prepared, PreparedImage)
            views.append(View(prepared.value, plan.offset, plan.base, plan.kind, plan.label))
            members.append(result[0])
            singles.append(result[1])
            map_ms += prepared.ms
            compare_ms += result[2]
        start = time.perf_counter()
        est = finite_estimate(self.aligner.combine(views, members, singles))
        compare_ms += (time.perf_counter() - start) * 1000
        live_item = self.image(live)
        assert isinstance(live_item, PreparedImage)
        self._estimates[key] = est, {"prepare_map_ms": map_ms, "prepare_live_ms": live_item.ms, "compare_ms": compare_ms}
        return self._estimates[key]

    def thumb(self, ref: ImageRef) -> tuple[Any, float]:
        """The similarity thumbnail of ``ref`` (``multi``'s ``select``) and what it cost (ms, 0 once kept)."""
        if ref.key in self._thumbs:
            return self._thumbs[ref.key], 0.0
        from tralign.methods.similarity import thumbnail

        start = time.perf_counter()
        self._thumbs[ref.key] = thumbnail(ref.load(color=self.aligner.color))
        return self._thumbs[ref.key], (time.perf_counter() - start) * 1000

    def select(self, plans: list[_ViewPlan], live: ImageRef) -> tuple[list[_ViewPlan], float, float]:
        """The views ``multi``'s ``select`` keeps (all without it), the thumbnails' cost for the map
        and for the live frame (its thumbnail and the ranking) in ms."""
        kinds = [p.kind for p in plans]
        if self.aligner.select is None or kinds.count("experience") <= self.aligner.select:
            return plans, 0.0, 0.0
        if self.aligner.select_by == "recent":  # the control needs no thumbnails
            return [plans[i] for i in self.aligner.selected(kinds, [None] * len(plans), None)], 0.0, 0.0
        thumbs = [self.thumb(p.ref) for p in plans]
        start = time.perf_counter()
        live_thumb, _ = self.thumb(live)
        keep = self.aligner.selected(kinds, [t for t, _ in thumbs], live_thumb)
        return [plans[i] for i in keep], sum(ms for _, ms in thumbs), (time.perf_counter() - start) * 1000

    # -- the maps of each track -------------------------------------------------------
    def _taught(self, index: int) -> _ViewPlan:
        return _ViewPlan(self.group.images[index], 0.0, 1.0, "taught", self.group.labels[index])

    def _experiences(self, taught: int, offsets: dict[int, float | None]) -> list[_ViewPlan]:
        plans = [self._taught(taught)]
        for j in sorted(offsets):
            offset = offsets[j]
            if offset is not None:
                plans.append(_ViewPlan(self.group.images[j], offset, 1.0, "experience", self.group.labels[j]))
        return plans

    def chain(self, taught: int, excluded: frozenset[int] = frozenset()) -> dict[int, float | None]:
        """``o_taught(j)`` of every session j (not excluded), built in time order (module docstring)."""
        key = (taught, excluded)
        if key in self._chains:
            return self._chains[key]
        offsets: dict[int, float | None] = {}
        first = min(excluded, default=len(self.group.images))
        if excluded:  # before the first excluded session the chain is the one without exclusions
            offsets = {j: o for j, o in self.chain(taught).items() if j < first}
        for j in range(len(self.group.images)):
            if j == taught or j in excluded or j in offsets:
                continue
            result = self.estimate(self._experiences(taught, offsets), self.group.images[j])
            offsets[j] = result[0].shift if not isinstance(result, FailedImage) else None
        self._chains[key] = offsets
        return offsets

    def plans(self, pair: Pair) -> list[_ViewPlan]:
        """The views of ``pair``'s map on this track."""
        _, taught, live = self.track.locate(pair)
        if self.track.name == "multi-experience":
            assert live is not None
            return self._experiences(taught, {j: o for j, o in self.chain(taught).items() if j < live})
        if self.track.name == "multi-experience-all":
            assert live is not None
            return self._experiences(taught, self.chain(taught, frozenset({live})))
        return self._neighbours(taught)

    def _neighbours(self, index: int) -> list[_ViewPlan]:
        plans = [self._taught(index)]
        taught_ref = self.group.images[index]
        # no image is further than the group holds: multi:k=1e18 looped that often (a hang)
        for step in range(1, min(self.aligner.k, len(self.group.images)) + 1):
            for q in (index - step, index + step):
                if not 0 <= q < len(self.group.images):
                    continue
                offset = 0.0
                if self.aligner.neighbour_offsets == "aligned":
                    result = self.members(taught_ref, self.group.images[q])  # x_q - x_taught
                    est = None if isinstance(result, FailedImage) else result[1]
                    if est is None or est.shift is None:
                        continue  # a neighbour the method cannot place is not used
                    offset = est.shift
                base = self.aligner.neighbour_base(step)
                plans.append(_ViewPlan(self.group.images[q], offset, base, "neighbour", f"{q - index:+d}"))
        return plans

    # -- the row ----------------------------------------------------------------------
    def row(self, dataset: str, label: str, pair: Pair) -> ResultRow:
        row = ResultRow.of(dataset, label, pair)
        try:
            result = self.estimate(self.plans(pair), pair.live_image)
        except Exception as err:  # one pair's failure must not stop the run
            return row.failed("no-estimate", f"method raised {type(err).__name__}: {err}")
        if isinstance(result, FailedImage):
            return row.failed(result.status, result.reason)
        est, ms = result
        return row.measured(est, ms["prepare_map_ms"], ms["prepare_live_ms"], ms["compare_ms"])


__all__ = ["GroupRun", "TrackJob", "track_aligner", "track_aligners", "track_jobs", "track_label", "track_rows"]
