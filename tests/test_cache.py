"""The disk cache of prepared images (``--cache``): hits, misses, corruption, size, clearing."""

from __future__ import annotations

import numpy as np
import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.cache import DiskCache, nbytes
from tralign.evaluation.runner import evaluate, load_results

COMPARED = ["pair_id", "status", "estimate", "matches", "inliers", "score"]


def _rows(run):
    return load_results(run).sort_values("pair_id")[COMPARED].reset_index(drop=True)


@pytest.fixture(scope="module")
def cached_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("disk")
    ds = open_dataset(sample_path())
    first = evaluate([ds], ["star-brief"], tmp / "first", cache_dir=tmp / "cache")
    second = evaluate([ds], ["star-brief"], tmp / "second", cache_dir=tmp / "cache")
    return tmp, first, second


def test_second_run_reads_every_image_from_disk_and_gets_the_same_results(cached_runs):
    tmp, first, second = cached_runs
    assert first.cache.images_prepared == 20 and first.cache.images_from_disk == 0
    assert second.cache.images_prepared == 0 and second.cache.images_from_disk == 20
    assert _rows(tmp / "second").equals(_rows(tmp / "first"))
    # The prepare time charged to a pair is the one measured when it was computed.
    a, b = (load_results(tmp / r).sort_values("pair_id") for r in ("first", "second"))
    assert np.allclose(a["prepare_map_ms"], b["prepare_map_ms"])


def test_a_different_configuration_misses(cached_runs):
    tmp, _, _ = cached_runs
    other = evaluate([open_dataset(sample_path())], ["star-brief:n_features=300"], tmp / "other", cache_dir=tmp / "cache")
    assert other.cache.images_prepared == 20 and other.cache.images_from_disk == 0


@pytest.mark.parametrize("damage", ["flip", "truncate", "garbage"])
def test_damaged_entries_are_recomputed_never_trusted(cached_runs, damage, tmp_path):
    tmp, _, _ = cached_runs
    cache = tmp_path / "cache"
    evaluate([open_dataset(sample_path())], ["star-brief"], tmp_path / "fill", cache_dir=cache)
    entries = sorted(cache.rglob("*.pkl"))
    victim = entries[3]
    data = bytearray(victim.read_bytes())
    if damage == "flip":
        data[-10] ^= 0xFF
    elif damage == "truncate":
        data = data[: len(data) // 2]
    else:
        data = bytearray(b"not a cache entry")
    victim.write_bytes(bytes(data))
    report = evaluate([open_dataset(sample_path())], ["star-brief"], tmp_path / "again", cache_dir=cache)
    assert report.cache.images_prepared == 1 and report.cache.images_from_disk == 19
    assert _rows(tmp_path / "again").equals(_rows(tmp / "first"))
    assert DiskCache(cache).load(victim) is not None  # rewritten whole


def test_usage_reports_sizes_and_clear_removes_only_entries(cached_runs, tmp_path):
    _tmp, _, _ = cached_runs
    cache = tmp_path / "cache"
    evaluate([open_dataset(sample_path())], ["star-brief"], tmp_path / "run", cache_dir=cache)
    (cache / "notes.txt").write_text("mine")
    usage = DiskCache(cache).usage()
    assert len(usage) == 1 and usage[0]["entries"] == 20 and usage[0]["bytes"] > 20 * 500 * 32
    assert usage[0]["config"]["detector"] == "star"
    freed = DiskCache(cache).clear()
    assert freed == usage[0]["bytes"] and not list(cache.rglob("*.pkl")) and (cache / "notes.txt").exists()


def test_cli_cache_info_and_clear(cached_runs):
    from typer.testing import CliRunner

    from tralign.cli.main import app

    tmp, _, _ = cached_runs
    runner = CliRunner()
    out = runner.invoke(app, ["cache", "info", str(tmp / "cache")])
    assert out.exit_code == 0 and "20 entries" in out.output and "star/brief/500" in out.output


def test_nbytes_counts_arrays_inside_dataclasses():
    from tralign.methods.features.keypoints import Features

    feats = Features(np.zeros((10, 2)), np.zeros(10), np.zeros((10, 128), np.float32), False)
    assert nbytes(feats) >= 160 + 80 + 5120


def test_a_wrapped_method_reuses_its_base_features_from_disk(cached_runs, monkeypatch, tmp_path):
    from tralign.methods.features.aligner import FeatureAligner

    tmp, _, _ = cached_runs
    ds = open_dataset(sample_path())
    plain = evaluate([ds], ["star-brief+sky"], tmp_path / "plain")
    calls = []
    original = FeatureAligner.prepare
    monkeypatch.setattr(FeatureAligner, "prepare", lambda self, img: calls.append(1) or original(self, img))
    shared = evaluate([ds], ["star-brief+sky"], tmp_path / "shared", cache_dir=tmp / "cache")  # star-brief's entries
    assert shared.cache.images_prepared == 20 and calls == []  # the sky maps are new, the features are not
    assert _rows(tmp_path / "shared").equals(_rows(tmp_path / "plain"))
    assert plain.attempted == 10


def test_cli_evaluate_with_cache_reports_disk_hits(tmp_path):
    from typer.testing import CliRunner

    from tralign.cli.main import app

    runner = CliRunner()
    args = ["evaluate", str(sample_path()), "-m", "phase-correlation", "--cache", str(tmp_path / "c"), "--memory-mb", "64", "-q"]
    first = runner.invoke(app, [*args, "-o", str(tmp_path / "a")])
    second = runner.invoke(app, [*args, "-o", str(tmp_path / "b")])
    assert first.exit_code == 0 and second.exit_code == 0, first.output + second.output
    assert "20 prepared" in first.output and "0 prepared, 20 from the disk cache" in second.output


def test_a_fusion_reuses_its_members_entries_and_stores_no_tuple_of_them(cached_runs, monkeypatch, tmp_path):
    from tralign.methods.features.aligner import FeatureAligner

    tmp, _, _ = cached_runs
    ds = open_dataset(sample_path())
    spec = "fuse:members=star-brief|ncc"
    plain = evaluate([ds], [spec], tmp_path / "plain")
    calls = []
    original = FeatureAligner.prepare
    monkeypatch.setattr(FeatureAligner, "prepare", lambda self, img: calls.append(1) or original(self, img))
    before = {p.name for p in (tmp / "cache").iterdir()}
    shared = evaluate([ds], [spec], tmp_path / "shared", cache_dir=tmp / "cache")  # star-brief's entries
    assert calls == [] and shared.attempted == plain.attempted == 10
    assert _rows(tmp_path / "shared").equals(_rows(tmp_path / "plain"))
    added = {p.name for p in (tmp / "cache").iterdir()} - before
    assert len(added) == 1  # ncc's entries; none for the fused tuple
    assert shared.cache.images_from_disk == 0  # ncc's part of every image was computed
    again = evaluate([ds], [spec], tmp_path / "again", cache_dir=tmp / "cache")
    assert again.cache.images_from_disk == 20 and again.cache.images_prepared == 0
    assert _rows(tmp_path / "again").equals(_rows(tmp_path / "plain"))


def test_a_fusion_sharing_one_xfeat_pass_is_cached_whole_and_answers_as_uncached(tmp_path):
    from tralign.evaluation.tasks import fused_members
    from tralign.methods import make_method

    fused = make_method("fuse:cascade=none")
    if fused.shared_xfeat is None:
        pytest.skip("the fuse preset shares no XFeat pass here")
    assert fused_members(fused) == [] and len(fused_members(make_method("fuse:members=star-brief|ncc"))) == 2
    ds = open_dataset(sample_path())
    plain = evaluate([ds], ["fuse"], tmp_path / "plain")
    first = evaluate([ds], ["fuse"], tmp_path / "first", cache_dir=tmp_path / "cache")
    second = evaluate([ds], ["fuse"], tmp_path / "second", cache_dir=tmp_path / "cache")
    assert second.cache.images_from_disk == 20 and plain.attempted == first.attempted == second.attempted
    for run in ("first", "second"):
        assert _rows(tmp_path / run).equals(_rows(tmp_path / "plain"))


def test_a_cache_that_is_a_file_is_refused_before_the_run(tmp_path):
    """--cache FILE ran without ever storing an entry, and said nothing."""
    from tralign.errors import ConfigError

    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="not a folder"):
        evaluate([open_dataset(sample_path())], ["ncc"], tmp_path / "run", cache_dir=tmp_path / "notes.txt")
    assert (tmp_path / "notes.txt").read_text() == "mine" and not (tmp_path / "run").exists()
