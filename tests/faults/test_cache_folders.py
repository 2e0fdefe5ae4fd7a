"""Issue 25, items 1, 8 and 14: the caches on disk delete only what tralign wrote, never trust
a damaged entry, and never read what another version of the code left."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from helpers import sample_images, write_csv
from helpers import tralign as run_cli

from conftest import textured_image
from tralign.datasets import open_dataset
from tralign.evaluation.cache import DiskCache, config_hash, pixel_hash
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.tasks import PreparedImage
from tralign.heatmaps.selective_search import SelectiveSearchConfig, selective_search_boxes, selective_search_map
from tralign.methods import make_method

COMPARED = ["pair_id", "status", "estimate", "matches", "inliers"]


def tralign(monkeypatch, capsys, *args: object) -> tuple[int, str]:
    code, _, err = run_cli(monkeypatch, capsys, *args)
    return code, err


@pytest.fixture
def manifest(tmp_path):
    pairs = sample_images(tmp_path / "data", n=2, scale=0.5)
    return write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0} for a, b in pairs])


# --- item 1: `tralign cache clear` ---------------------------------------------------------


def test_cache_clear_removes_the_entries_and_leaves_a_users_files(monkeypatch, capsys, manifest, tmp_path):
    cache = tmp_path / "c"
    (cache / "my_thesis").mkdir(parents=True)
    (cache / "my_thesis" / "ch1.tex").write_text("text")
    hash_like = cache / "0123456789abcdef0123"  # named like a configuration folder, but the user's
    hash_like.mkdir()
    (hash_like / "notes.txt").write_text("mine")
    evaluate([open_dataset(manifest)], ["orb"], tmp_path / "run", cache_dir=cache)
    assert list(cache.rglob("*.pkl"))
    code, err = tralign(monkeypatch, capsys, "cache", "clear", cache)
    assert code in (None, 0), err
    assert (cache / "my_thesis" / "ch1.tex").read_text() == "text" and (hash_like / "notes.txt").read_text() == "mine"
    assert not list(cache.rglob("*.pkl"))


def test_cache_clear_refuses_a_folder_tralign_did_not_mark(monkeypatch, capsys, tmp_path):
    folder = tmp_path / "home"
    (folder / "my_thesis").mkdir(parents=True)
    (folder / "my_thesis" / "ch1.tex").write_text("text")
    code, err = tralign(monkeypatch, capsys, "cache", "clear", folder)
    assert code == 2 and "not a tralign cache folder" in err and str(folder) in err
    assert (folder / "my_thesis" / "ch1.tex").read_text() == "text"


# --- item 8: the Selective Search box cache ------------------------------------------------


@pytest.mark.parametrize("damage", ["empty", "nan"])
def test_a_damaged_box_entry_is_recomputed_and_repaired(tmp_path, monkeypatch, damage):
    monkeypatch.setenv("TRALIGN_CACHE", str(tmp_path))
    img = textured_image(width=300, height=120, seed=4)
    cfg = SelectiveSearchConfig(width=150)
    truth = selective_search_map(img, cfg, cache=False)
    assert np.array_equal(selective_search_map(img, cfg), truth)  # fills the cache
    (entry,) = tmp_path.glob("selsearch/**/*.npy")
    if damage == "empty":
        entry.write_bytes(b"")  # was EOFError and "no estimate" on every later run
    else:
        boxes = selective_search_boxes(img, cfg)
        with entry.open("wb") as f:  # a well-formed .npy full of NaN was trusted
            np.save(f, np.full_like(boxes, np.nan))
    assert np.array_equal(selective_search_map(img, cfg), truth)
    assert len(list(tmp_path.glob("selsearch/**/*.npy"))) == 1
    calls = []
    from tralign.heatmaps.cache import ArrayCache
    from tralign.heatmaps.selective_search import valid_boxes

    again = ArrayCache("selsearch", cfg.as_dict(), valid=valid_boxes).get_or_compute(img, lambda im: calls.append(1))
    assert calls == [] and np.isfinite(again).all()  # rewritten whole: read back, not computed


# --- item 14: a code version in the disk cache's key ----------------------------------------


def test_an_entry_an_older_tralign_left_is_not_used(manifest, tmp_path):
    ds = open_dataset(manifest)
    evaluate([ds], ["orb"], tmp_path / "plain")
    cache = tmp_path / "cache"
    config = json.loads(json.dumps(make_method("orb").config(), default=str))
    # What a tralign whose key held the configuration only wrote: a checksum-valid entry holding
    # an object of another shape.
    disk = DiskCache(cache)
    for pair in ds:
        for ref in (pair.map_image, pair.live_image):
            key = pixel_hash(ref.load())
            old = cache / config_hash(config) / key[:2] / f"{key}.pkl"
            disk.store(old, PreparedImage({"keypoints": "of another version"}, 1.0), config)
    report = evaluate([ds], ["orb"], tmp_path / "cached", cache_dir=cache)
    assert report.cache.images_from_disk == 0 and report.cache.images_prepared == 4
    plain, cached = (
        load_results(tmp_path / r).sort_values("pair_id")[COMPARED].reset_index(drop=True) for r in ("plain", "cached")
    )
    assert cached.equals(plain) and (cached["status"] == "ok").all()


def test_entries_of_another_code_version_are_never_read(manifest, tmp_path, monkeypatch):
    from tralign.evaluation import cache as cache_module

    ds = open_dataset(manifest)
    evaluate([ds], ["orb"], tmp_path / "first", cache_dir=tmp_path / "cache")
    monkeypatch.setattr(cache_module, "code_version", lambda: "a-later-tralign")
    later = evaluate([ds], ["orb"], tmp_path / "later", cache_dir=tmp_path / "cache")
    assert later.cache.images_from_disk == 0 and later.cache.images_prepared == 4
    again = evaluate([replace(ds)], ["orb"], tmp_path / "again", cache_dir=tmp_path / "cache")
    assert again.cache.images_from_disk == 4
