"""Reliability item 9: the cache of prepared images is bounded by bytes, hands out read-only
images, and oversized images are refused with a message naming the file."""

from __future__ import annotations

import shutil

import cv2
import numpy as np

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.cache import MemoryCache
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.worklist import locality_indices
from tralign.methods import make_method

COMPARED = ["pair_id", "status", "estimate", "matches", "inliers", "score"]


def test_lru_keeps_the_bytes_under_the_bound_and_evicts_the_least_recent():
    cache = MemoryCache(max_bytes=3000)
    for key in "abc":
        cache.put(key, np.zeros(1000, np.uint8))
    assert cache.get("a") is not None  # a is now the most recent, b the least
    cache.put("d", np.zeros(1000, np.uint8))
    assert "b" not in cache and all(k in cache for k in "acd")
    assert cache.stats.bytes <= 3000 and cache.stats.peak_bytes <= 3000 and cache.stats.evictions == 1
    cache.put("huge", np.zeros(5000, np.uint8))  # larger than the bound: not kept, nothing evicted for it
    assert "huge" not in cache and len(cache) == 3


def _rows(run):
    return load_results(run).sort_values("pair_id")[COMPARED].reset_index(drop=True)


def test_a_tiny_cache_changes_the_memory_not_the_results(tmp_path):
    ds = open_dataset(sample_path())
    big = evaluate([ds], ["ncc"], tmp_path / "big")
    # One NCC image is 1.5 MB of float32: a 2 MB bound holds one image at a time.
    small = evaluate([ds], ["ncc"], tmp_path / "small", memory_bytes=2 << 20)
    assert small.cache.memory_peak_bytes <= 2 << 20 < big.cache.memory_peak_bytes
    assert small.cache.memory_evictions > 0
    assert _rows(tmp_path / "small").equals(_rows(tmp_path / "big"))


def test_memory_stays_flat_as_pairs_grow(tmp_path):
    from tralign.datasets.synthetic import known_shift_pairs

    images = sorted(sample_path().rglob("*.jpg"))
    peaks = []
    for n in (1, 4):
        ds = known_shift_pairs(images, pairs_per_image=n, crop_width=0.5, name=f"ks{n}")
        report = evaluate([ds], ["ncc"], tmp_path / f"run{n}", memory_bytes=8 << 20)
        assert report.attempted == len(ds)
        peaks.append(report.cache.memory_peak_bytes)
    assert peaks[1] <= 8 << 20 and peaks[1] <= 1.2 * peaks[0]


def test_images_given_to_methods_are_read_only(tmp_path, monkeypatch):
    seen = []
    cls = type(make_method("ncc"))
    original = cls.prepare
    monkeypatch.setattr(cls, "prepare", lambda self, img: seen.append(img.flags.writeable) or original(self, img))
    evaluate([open_dataset(sample_path())], ["ncc"], tmp_path / "run")
    assert seen and not any(seen)


def test_oversized_images_are_refused_with_their_name_and_the_rest_go_on(tmp_path):
    root = tmp_path / "sample"
    shutil.copytree(sample_path(), root)
    big = root / "season_01" / "000000030.jpg"
    cv2.imwrite(str(big), cv2.resize(cv2.imread(str(big), cv2.IMREAD_GRAYSCALE), (4096, 1536)))  # 6.3 MP
    report = evaluate([open_dataset(root)], ["phase-correlation"], tmp_path / "run", max_pixels=4_000_000)
    assert len(report.errors) == 1 and "000000030.jpg" in report.errors[0] and "4.0 MP" in report.errors[0]
    frame = load_results(tmp_path / "run")
    assert (frame["status"] == "error").sum() == 1 and (frame["status"] != "error").sum() == 9


def test_pairs_sharing_images_are_run_together():
    # Two places, all-pairs within each, listed interleaved: the order puts each place's pairs together.
    pairs = [("p1/a", "p1/b"), ("p2/a", "p2/b"), ("p1/a", "p1/c"), ("p2/b", "p2/c"), ("p1/b", "p1/c")]
    ordered = [pairs[i] for i in locality_indices(pairs, key=lambda p: p)]
    places = [p[0].split("/")[0] for p in ordered]
    assert places == sorted(places) and sorted(ordered) == sorted(pairs)
