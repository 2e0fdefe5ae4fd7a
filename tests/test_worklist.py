"""The work list: every method on every data set, in locality order, without finished pairs."""

from __future__ import annotations

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.worklist import make_worklist


def test_finished_pairs_are_left_out_of_the_work_list():
    ds = open_dataset(sample_path())
    done = {(ds.name, "ncc", ds.pairs[0].id), (ds.name, "ncc", ds.pairs[3].id)}
    todo, skipped = make_worklist([ds], ["ncc", "orb"], finished=done)
    assert skipped == 2 and len(todo) == 18
    assert {(s, p.id) for s, _, p in todo}.isdisjoint({("ncc", ds.pairs[0].id), ("ncc", ds.pairs[3].id)})
