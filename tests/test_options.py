"""ExecutionOptions: one record of how a run runs, and the experiment's share of it."""

from __future__ import annotations

from pathlib import Path

import pytest

from tralign.evaluation.experiment import Experiment
from tralign.evaluation.options import DEFAULT_MAX_PIXELS, DEFAULT_MEMORY_BYTES, ExecutionOptions


def test_settings_replace_fields_and_an_unknown_one_is_named():
    options = ExecutionOptions().with_settings(jobs=2, dask="local")
    assert (options.jobs, options.dask, options.memory_bytes, options.max_pixels) == (
        2,
        "local",
        DEFAULT_MEMORY_BYTES,
        DEFAULT_MAX_PIXELS,
    )
    with pytest.raises(TypeError, match=r"unknown execution setting.*memory_mb"):
        options.with_settings(memory_mb=10)


def test_an_experiment_brings_its_jobs_threads_and_flush_interval():
    experiment = Experiment(datasets=[], methods=["ncc"], out=Path("runs/x"), jobs=3, threads=2, flush_seconds=0.5)
    options = experiment.execution(cache_dir="cache", max_pixels=None)
    assert (options.jobs, options.threads, options.flush_seconds) == (3, 2, 0.5)
    assert options.cache_dir == "cache" and options.max_pixels is None
