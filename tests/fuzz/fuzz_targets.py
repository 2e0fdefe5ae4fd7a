"""What the fuzz tests run inside the sandbox (tests/fuzz/fuzzing.py): each function takes
paths and plain values, does what a user's command would do with them, and returns a plain
summary for the test to check. A TralignError is a clean refusal; anything else escaping
is a failure of the property."""

from __future__ import annotations

import contextlib
import io
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from tralign.datasets import open_dataset
from tralign.evaluation.tasks import TaskSettings, Workbench, compare_chunk, prepare_image
from tralign.types import ImageRef, Pair


def _finite_or_none(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isfinite(value))


def load_dataset(path: str, loader: str | None = None, options: dict | None = None) -> dict[str, Any]:
    """Open a data set, check it as ``tralign validate`` does, and hash it as ``evaluate`` does."""
    from tralign.cli.validate import validate_dataset

    ds = open_dataset(path, loader=loader, **(options or {}))
    report = validate_dataset(ds)
    return {
        "pairs": [(p.id, p.gt_shift, str(p.map_image.path), str(p.live_image.path)) for p in ds.pairs],
        "problems": [str(p) for p in ds.problems],
        "problem_paths": [str(p.path) if p.path is not None else None for p in ds.problems],
        "checksum": ds.checksum(),
        "errors": report.errors,
        "sizes": sorted(report.sizes),
        "finite": all(_finite_or_none(p.gt_shift) for p in ds.pairs),
    }


def _shifted_pair(shift: int = 7, width: int = 160, height: int = 64) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    import cv2

    base = cv2.resize(rng.random((height // 4, (width + 40) // 4)).astype(np.float32), (width + 40, height))
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    x0 = 20
    return base[:, x0 : x0 + width].copy(), base[:, x0 - shift : x0 - shift + width].copy()


def run_method(spec: str) -> dict[str, Any]:
    """Build a method from its spec and run it on one pair the way the runner does."""
    import cv2

    from tralign.methods import make_method

    aligner = make_method(spec)
    with tempfile.TemporaryDirectory() as tmp:
        map_img, live_img = _shifted_pair()
        paths = [Path(tmp) / "map.png", Path(tmp) / "live.png"]
        for p, img in zip(paths, (map_img, live_img), strict=True):
            cv2.imwrite(str(p), img)
        pair = Pair("p", ImageRef(paths[0]), ImageRef(paths[1]), gt_shift=7.0)
        items = {ref.key: prepare_image(aligner, ref) for ref in (pair.map_image, pair.live_image)}
        row = compare_chunk(Workbench(TaskSettings(), {spec: aligner}), spec, "fuzz", [pair], items)[0]
    return {
        "config": json.loads(json.dumps(aligner.config(), default=str)),
        "status": row.status,
        "estimate": row.estimate,
        "reason": row.reason or "",
    }


def load_experiment(path: str) -> dict[str, Any]:
    from tralign.evaluation.experiment import Experiment

    experiment = Experiment.from_file(path)
    experiment.validate(path)
    return experiment.to_dict()


def cli(args: list[str], cwd: str | None = None) -> dict[str, Any]:
    """``tralign ARGS``: its exit status and what it printed."""
    import os

    from tralign.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    old_argv, old_cwd = sys.argv, os.getcwd()
    sys.argv = ["tralign", *args]
    code: Any = 0
    try:
        if cwd:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
            except SystemExit as stop:
                code = stop.code
    finally:
        sys.argv = old_argv
        os.chdir(old_cwd)
    return {"code": 0 if code is None else code, "out": out.getvalue(), "err": err.getvalue()}


def read_run(run_dir: str) -> dict[str, Any]:
    """What ``summary`` and a resuming ``evaluate`` read of a run folder."""
    from tralign.evaluation.metrics import summarize
    from tralign.evaluation.runner import load_results
    from tralign.evaluation.store import RunStore
    from tralign.reporting.summary import format_summary

    store = RunStore(run_dir)
    meta = store.read_meta()
    done = store.finished_keys()
    frame = load_results(run_dir)
    table = summarize(frame)
    text = format_summary(table, "json", threshold=5.0)

    def refuse(constant: str) -> None:
        raise ValueError(f"summary JSON holds {constant}")

    rows = json.loads(text, parse_constant=refuse)
    return {"meta_keys": sorted(meta), "done": len(done), "rows": rows, "n": len(frame)}


def map_places(folder: str) -> list[float]:
    from tralign.api import Map

    m = Map.from_folder(folder)
    return [p.distance for p in m.places]


def import_bag(bag: str, out: str, every: str | None) -> dict[str, Any]:
    import csv

    from tralign.datasets.rosbag import import_bag as run_import

    info = run_import(bag, "/camera/image", out, every=every)
    with open(info["csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    return {"rows": rows, "problems": info["problems"]}


def load_model(folder: str) -> dict[str, Any]:
    return run_method(f"snn:model={folder}")


def save_weights_of_another_shape(path: str) -> None:
    import torch

    torch.save({"log_scale": torch.zeros(3, 3)}, path)


def map_experiences(folder: str) -> dict[str, Any]:
    """Read a map folder with its experiences, use each as ``multi`` would (its image loaded) and save
    them again, as a repeat that adds one does; the experiences read and every file's digest after."""
    from tralign.api import Map

    m = Map.from_folder(folder)
    experiences = []
    for place in m.places:
        for exp in place.experiences:
            shape = exp.load().shape
            experiences.append(
                {"place": place.index, "label": exp.label, "offset": exp.offset, "path": str(exp.path), "shape": shape}
            )
    m.save_experiences()
    return {"experiences": experiences, "digests": digests(Path(folder))}


def digests(root: Path) -> dict[str, str]:
    """Each regular file under ``root``: its SHA-256, or its size for a large one (an 8 GB sparse
    image is never read whole)."""
    import hashlib

    out = {}
    for p in root.rglob("*"):
        if p.is_file():
            size = p.stat().st_size
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest() if size < 1 << 24 else f"size {size}"
    return out


def taught_profile(path: str) -> list[list[float]]:
    from tralign.nav.controller import TaughtProfile

    return TaughtProfile.from_bearnav(path).rows.tolist()
