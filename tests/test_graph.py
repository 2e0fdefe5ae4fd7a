"""The scheduler: every pair once, every image prepared once per method, nothing held at the end."""

from __future__ import annotations

import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.executors import SerialExecutor
from tralign.evaluation.graph import GraphStats, LocalScheduler
from tralign.evaluation.options import ExecutionOptions
from tralign.evaluation.tasks import TaskSettings, Workbench
from tralign.evaluation.worklist import make_worklist


@pytest.mark.parametrize("block_pairs, chunk_pairs, lookahead_blocks", [(32, 8, 2), (3, 2, 1), (1, 1, 3)])
def test_small_blocks_and_chunks_give_every_pair_once_and_prepare_each_image_once(block_pairs, chunk_pairs, lookahead_blocks):
    ds = open_dataset(sample_path())
    twice = open_dataset(sample_path(), name="again")  # the same images under another name
    todo, skipped = make_worklist([ds, twice], ["ncc", "phase-correlation"], finished=set())
    assert skipped == 0 and len(todo) == 40
    options = ExecutionOptions(block_pairs=block_pairs, chunk_pairs=chunk_pairs, lookahead_blocks=lookahead_blocks)
    stats = GraphStats()
    scheduler = LocalScheduler(todo, SerialExecutor(), Workbench(TaskSettings()), options, stats)
    rows = list(scheduler.rows())
    assert sorted((r.dataset, r.method, r.pair_id) for r in rows) == sorted((d, s, p.id) for s, d, p in todo)
    images = {ref.key for _, _, p in todo for ref in (p.map_image, p.live_image)}
    assert stats.images_prepared == 2 * len(images) and stats.image_failures == 0  # per method, once
    # an image leaves the memory cache after its last pair: nothing is left once the run is done
    assert len(scheduler.memory) == 0 and not scheduler.held and not scheduler.waiting
