"""The run folder's record of its inputs (``inputs.parquet``): read back on resume to find changed pairs."""

from __future__ import annotations

import os
from dataclasses import replace

import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.errors import TralignError
from tralign.evaluation.inputs import read_inputs
from tralign.evaluation.runner import evaluate


@pytest.mark.parametrize("kind", ["fifo", "folder", "dangling link"])
def test_a_record_that_is_not_a_file_is_refused_on_resume_and_left_alone(tmp_path, kind):
    # it read as a run from before the record existed: no pair was checked for changed images, and the
    # entry was then replaced (a folder: the resume failed writing, after meta.json had been rewritten)
    ds = open_dataset(sample_path())
    ds = replace(ds, pairs=ds.pairs[:1])
    run = tmp_path / "run"
    evaluate([ds], ["ncc"], run, flush_seconds=0)
    record = run / "inputs.parquet"
    record.unlink()
    {"fifo": lambda: os.mkfifo(record), "folder": record.mkdir, "dangling link": lambda: record.symlink_to(tmp_path / "gone")}[
        kind
    ]()
    with pytest.raises(TralignError, match=r"inputs.parquet: not a regular file"):
        read_inputs(run)
    with pytest.raises(TralignError, match=r"inputs.parquet: not a regular file"):
        evaluate([ds], ["ncc"], run, flush_seconds=0)
    assert os.path.lexists(record) and not record.is_file()
    assert read_inputs(tmp_path / "no-run") is None  # none at all: a run from before the record, as before
