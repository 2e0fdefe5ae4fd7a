"""Item 1: no method may change the images the runner shares between pairs.

Black-box through ``evaluate`` (the cache may be rewritten): the same pair is listed twice
after other pairs that reuse its map image, and every registered method must give the same
answer both times, serially and with two worker processes.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers import sample_images, write_csv

from tralign.datasets import open_dataset
from tralign.evaluation.runner import evaluate, load_results
from tralign.methods import METHODS, Preset, make_method
from tralign.methods.base import Aligner
from tralign.types import Estimate

COLUMNS = ["pair_id", "estimate", "status", "matches", "inliers"]


def _available_methods() -> list[str]:
    names = []
    for name in METHODS.names():
        try:
            make_method(name)
        except ImportError:  # an optional dependency is missing: nothing to run
            continue
        names.append(name)
    return names


def _repeated_pair_manifest(folder, scale=0.5):
    (a_map, a_live), (_, b_live) = sample_images(folder, n=2, scale=scale)
    rows = [
        {"id": "first", "map": a_map, "live": a_live, "gt": 0},
        {"id": "reuse-map", "map": a_map, "live": b_live, "gt": 0},
        {"id": "again", "map": a_map, "live": a_live, "gt": 0},
    ]
    return write_csv(folder / "pairs.csv", rows)


@pytest.fixture
def repeated_pair_manifest(tmp_path):
    return _repeated_pair_manifest(tmp_path)


@pytest.fixture(scope="module")
def serial_runs(tmp_path_factory):
    """Every method on a repeated-pair manifest, serially, run once for both slow tests below:
    (manifest, methods, results) per image scale. The networks that take seconds per image
    (``Preset.slow``: ALIKED, DISK) see the sample at 0.35 (358 x 134 px), the others at 0.5,
    a size where every method answers every pair (smaller, STAR finds no keypoints)."""
    methods = _available_methods()
    slow = [m for m in methods if getattr(METHODS.get(m), "slow", False)]
    runs = []
    for scale, chosen in ((0.5, [m for m in methods if m not in slow]), (0.35, slow)):
        if chosen:
            folder = tmp_path_factory.mktemp(f"shared-images-{scale}")
            manifest = _repeated_pair_manifest(folder, scale)
            evaluate([open_dataset(manifest)], chosen, folder / "serial")
            runs.append((manifest, chosen, load_results(folder / "serial")))
    return runs


@pytest.mark.slow
def test_every_method_gives_the_same_answer_for_a_pair_seen_twice(serial_runs):
    methods = [m for _, chosen, _ in serial_runs for m in chosen]
    frame = pd.concat([frame for _, _, frame in serial_runs]).sort_values("method")
    first = frame[frame["pair_id"] == "first"].set_index("method")[COLUMNS[1:]]
    again = frame[frame["pair_id"] == "again"].set_index("method")[COLUMNS[1:]]
    assert len(first) == len(methods) == len(_available_methods())
    differ = first.index[~((first == again) | (first.isna() & again.isna())).all(axis=1)]
    assert differ.empty, f"a second look at the same pair changed the answer of {list(differ)}"


@pytest.mark.slow
def test_serial_and_two_jobs_agree_for_every_method(serial_runs, tmp_path):
    key = ["method", "pair_id"]
    for i, (manifest, methods, serial) in enumerate(serial_runs):
        evaluate([open_dataset(manifest)], methods, tmp_path / f"parallel-{i}", jobs=2)
        serial = serial.sort_values(key).reset_index(drop=True)
        parallel = load_results(tmp_path / f"parallel-{i}").sort_values(key).reset_index(drop=True)
        assert serial[key + COLUMNS[1:]].equals(parallel[key + COLUMNS[1:]]), methods


def test_phase_correlation_leaves_its_inputs_alone():
    rng = np.random.default_rng(0)
    aligner = make_method("phase-correlation")
    map_img, live_img = (aligner.prepare((rng.random((64, 128)) * 255).astype(np.uint8)) for _ in range(2))
    before = map_img.copy(), live_img.copy()
    first = aligner.compare(map_img, live_img)
    assert np.array_equal(map_img, before[0]) and np.array_equal(live_img, before[1])
    assert aligner.compare(map_img, live_img).shift == first.shift


class _InPlaceWriter(Aligner):
    """A deliberately bad method: it writes into the images it is given."""

    name = "writes-its-input"

    def config(self):
        return {"class": "InPlaceWriter"}

    def prepare(self, img):
        return img.astype(np.float32)

    def compare(self, map_img, live_img):
        map_img *= 0.5
        return Estimate(shift=float(map_img.mean()))


def test_the_runner_hands_out_read_only_images(repeated_pair_manifest, tmp_path, monkeypatch):
    monkeypatch.setitem(METHODS._items, "writes-its-input", Preset.of("writes-its-input", _InPlaceWriter))
    evaluate([open_dataset(repeated_pair_manifest)], ["writes-its-input"], tmp_path / "run")
    frame = load_results(tmp_path / "run")
    # the write fails loudly on every pair instead of silently changing later answers
    assert (frame["status"] == "no-estimate").all()
    assert frame["reason"].str.contains("read-only").all()
