"""Issue 25, item 10: a pool worker that dies (the OOM killer: SIGKILL) no longer ends a
``--jobs 2`` run with a BrokenProcessPool traceback. The pool is restarted and the tasks it
lost run again, one at a time; an image or pair that kills its worker again is recorded as an
input/worker error (retried by the next run) and the other pairs are computed as usual."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers import sample_images, write_csv

from tralign.datasets import open_dataset
from tralign.evaluation.cache import pixel_hash
from tralign.evaluation.runner import evaluate, load_results
from tralign.methods import METHODS
from tralign.methods.base import Aligner
from tralign.types import Estimate

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="forked workers and SIGKILL: Linux")

#: what the test method does, read by the (forked) workers: which image or pair kills its
#: worker, and a marker file that limits the kill to the first attempt when set
TARGET: dict[str, object] = {}


class Killer(Aligner):
    """Aligns by the mean column of brightness; SIGKILLs its own process on the target image."""

    name = "test-killer"

    def __init__(self, stage: str = "prepare"):
        self.stage = stage

    def config(self) -> dict:
        return {"class": "Killer", "stage": self.stage}

    def _maybe_die(self, key: str) -> None:
        if key != TARGET.get("key") or os.getpid() == TARGET.get("driver"):
            return
        once = TARGET.get("once")
        if once is not None:
            if Path(once).exists():
                return
            Path(once).write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)  # what the OOM killer does

    def prepare(self, img: np.ndarray):
        if self.stage == "prepare":
            self._maybe_die(pixel_hash(img))
        profile = img.astype(float).mean(axis=0)
        return profile, pixel_hash(img)

    def compare(self, map_prep, live_prep) -> Estimate:
        if self.stage == "compare":
            self._maybe_die(live_prep[1])
        (a, _), (b, _) = map_prep, live_prep
        return Estimate(shift=float(np.argmax(b) - np.argmax(a)), confidence=1.0)


@pytest.fixture
def killer(monkeypatch):
    monkeypatch.setenv("TRALIGN_START_METHOD", "fork")  # the workers inherit the registration below
    METHODS.register("test-killer", Killer)
    TARGET.clear()
    TARGET["driver"] = os.getpid()
    yield
    METHODS._items.pop("test-killer", None)
    METHODS._docs.pop("test-killer", None)
    TARGET.clear()


@pytest.fixture
def data(tmp_path):
    pairs = sample_images(tmp_path / "data", n=6, scale=0.25)
    manifest = write_csv(
        tmp_path / "data" / "m.csv", [{"id": f"p{i}", "map": a, "live": b, "gt": 0} for i, (a, b) in enumerate(pairs)]
    )
    ds = open_dataset(manifest)
    return ds, pixel_hash(ds.pairs[2].live_image.load())


COMPARED = ["pair_id", "status", "estimate"]


def _rows(run):
    return load_results(run).sort_values("pair_id")[COMPARED].reset_index(drop=True)


def test_a_worker_killed_once_is_replaced_and_the_run_completes(killer, data, tmp_path):
    ds, target = data
    serial = evaluate([ds], ["test-killer"], tmp_path / "serial")
    TARGET.update(key=target, once=str(tmp_path / "killed"))
    report = evaluate([ds], ["test-killer"], tmp_path / "jobs", jobs=2)
    assert (tmp_path / "killed").exists()  # a worker did die
    assert report.errors == [] and report.attempted == serial.attempted == 6
    assert _rows(tmp_path / "jobs").equals(_rows(tmp_path / "serial"))


@pytest.mark.parametrize("stage", ["prepare", "compare"])
def test_an_image_that_always_kills_its_worker_is_an_input_error_and_the_rest_go_on(killer, data, tmp_path, stage):
    ds, target = data
    TARGET.update(key=target)
    spec = f"test-killer:stage={stage}"
    report = evaluate([ds], [spec], tmp_path / "run", jobs=2)
    frame = load_results(tmp_path / "run").set_index("pair_id")
    assert frame.loc["p2", "status"] == "error" and "worker process died" in frame.loc["p2", "reason"]
    assert (frame.drop(index="p2")["status"] == "ok").all() and len(frame) == 6
    assert len(report.errors) == 1 and "p2" in report.errors[0]
    TARGET.clear()  # fixed: the next run retries the pair, as any input error
    again = evaluate([ds], [spec], tmp_path / "run", jobs=2)
    assert again.attempted == 1 and (load_results(tmp_path / "run")["status"] == "ok").all()


@pytest.mark.parametrize(("stage", "chunk_pairs"), [("prepare", 8), ("compare", 8), ("prepare", 1)])
def test_on_dask_only_the_pairs_of_the_image_that_kills_its_worker_fail(killer, data, tmp_path, stage, chunk_pairs):
    """On Dask a batch of images (a chunk of pairs) was lost whole with its worker: the pairs of
    the other images in it were input errors too, and again at every re-run. Now the lost
    chunk's pairs run again one by one, each preparing its own images, as with the pool."""
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")
    ds, target = data
    TARGET.update(key=target)
    spec = f"test-killer:stage={stage}"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):  # KilledWorker at the first death
        report = evaluate([ds], [spec], tmp_path / "run", jobs=2, dask="local", chunk_pairs=chunk_pairs)
    frame = load_results(tmp_path / "run").set_index("pair_id")
    assert frame.loc["p2", "status"] == "error" and "worker process died" in frame.loc["p2", "reason"]
    assert (frame.drop(index="p2")["status"] == "ok").all() and len(frame) == 6
    assert len(report.errors) == 1 and "p2" in report.errors[0]
