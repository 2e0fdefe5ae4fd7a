"""The tasks: preparing images (disk cache, shared base features, bad input) and comparing pairs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.cache import DiskCache
from tralign.evaluation.tasks import (
    FailedImage,
    PreparedImage,
    TaskSettings,
    Workbench,
    compare_chunk,
    prepare_batch,
    prepare_image,
    workbench_of,
)
from tralign.methods import make_method
from tralign.types import ImageRef

WRAPPED = "ncc:min_confidence=0.1"  # an abstaining ncc: a method around a base method (``inner``)


def _refs():
    pair = open_dataset(sample_path()).pairs[0]
    return pair, pair.map_image


def test_a_wrapped_method_shares_its_base_features_on_disk_and_is_left_as_built(tmp_path):
    _, ref = _refs()
    wrapped, base = make_method(WRAPPED), make_method("ncc")
    inner = wrapped.inner
    disk = DiskCache(tmp_path)
    first = prepare_image(wrapped, ref, disk)
    assert isinstance(first, PreparedImage) and first.source == "computed"
    assert wrapped.inner is inner  # the engine changed no attribute of the method
    # the base method's own entry was written on the way: plain ncc now reads it from disk
    from_base = prepare_image(base, ref, disk)
    assert isinstance(from_base, PreparedImage) and from_base.source == "disk"
    assert np.array_equal(from_base.value, first.value)
    # a wrapper whose own entry is gone reads the base's, and is charged the time it took to compute
    for folder in tmp_path.iterdir():  # configuration folders (and the cache's CACHEDIR.TAG)
        if folder.is_dir() and "AbstainingAligner" in (folder / "config.json").read_text():
            for entry in folder.rglob("*.pkl"):
                entry.unlink()
    again = prepare_image(make_method(WRAPPED), ref, disk)
    assert isinstance(again, PreparedImage) and again.source == "computed" and again.ms >= from_base.ms


def test_bad_input_is_an_error_and_the_pairs_say_why():
    pair, ref = _refs()
    missing = ImageRef(Path("/nonexistent/map.png"))
    bench = Workbench(TaskSettings())
    good, bad = prepare_batch(bench, "ncc", [ref, missing])
    assert isinstance(good, PreparedImage) and isinstance(bad, FailedImage) and bad.status == "error"
    (row,) = compare_chunk(bench, "ncc", "ds", [pair], {pair.map_image.key: bad, pair.live_image.key: good})
    assert row.status == "error" and row.reason == bad.reason and not row.compared


def test_an_image_larger_than_the_limit_is_refused_with_its_path():
    _, ref = _refs()
    item = prepare_image(make_method("ncc"), ref, max_pixels=100)
    assert isinstance(item, FailedImage) and item.status == "error" and str(ref.path) in item.reason


def test_a_worker_builds_one_workbench_per_run_settings_and_the_driver_passes_its_own():
    settings = TaskSettings(cache_dir=None, max_pixels=123)
    assert workbench_of(settings) is workbench_of(TaskSettings(cache_dir=None, max_pixels=123))
    assert workbench_of(settings) is not workbench_of(TaskSettings(cache_dir=None, max_pixels=124))
    built = make_method("ncc")
    own = Workbench(settings, {"ncc": built})
    assert workbench_of(own) is own and own.aligner("ncc") is built
