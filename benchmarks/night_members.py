"""Per-member estimates of candidate methods under synthetic conditions, kept for offline fusion.

For each method spec, each pair of ``DATASET`` under each ``--condition`` (``clean`` = the real
pairs) at ``--severity``: prepare both images (through the same per-image disk cache as
``tralign evaluate --cache``), compare, and store a compact estimate (shift, confidence, the
member's fusion evidence: gated ``dx`` and vote weights, or the peak curve) in
``OUT/<condition>/<slug>.pkl``. An existing file is kept (delete it to recompute), so the run
resumes per method. ``summary`` prints failure rates; ``night_fusion.py`` fuses the stored
members under other rules without recomputing them.

    python benchmarks/night_members.py ../shared/data/stromovka --condition clean --condition night \
        --severity 0.9 -m grief-star-brief -m grief-star-brief+lit --cache /work/runs/cache --out /work/runs/members-strom
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import time
from pathlib import Path
from typing import Any

import numpy as np

from tralign.datasets import open_dataset
from tralign.datasets.conditions import with_condition
from tralign.evaluation.cache import DiskCache
from tralign.evaluation.executors import set_up_evaluation_process
from tralign.evaluation.tasks import PreparedImage
from tralign.methods import make_method

THRESHOLD = 35.0


def slug(spec: str) -> str:
    return hashlib.sha1(spec.encode()).hexdigest()[:10]


def compact(est: Any) -> dict[str, Any]:
    info = est.info or {}
    out = {"shift": est.shift, "confidence": est.confidence, "reason": est.reason, "n_matches": est.n_matches}
    out["n_inliers"] = est.n_inliers
    if "dx" in info:
        out["dx"] = np.asarray(info["dx"], np.float32)
        w = info.get("vote_weights")
        out["vote_weights"] = None if w is None else np.asarray(w, np.float32)
    curve = info.get("peak_curve", est.curve)
    if curve is not None:
        out["curve"] = (np.asarray(curve[0], np.float64), np.asarray(curve[1], np.float64))
    if "members" in info:
        out["members"] = info["members"]
    if info.get("evidence_only"):  # no answer, but fuse still sums its curve (Estimate.evidence_only)
        out["evidence_only"] = True
        out["evidence_confidence"] = float(info["evidence_confidence"])
    return out


class Images:
    """Each image of a condition loaded (and rendered) once, grey and colour, shared by all specs."""

    def __init__(self) -> None:
        self.store: dict[tuple[str, bool], np.ndarray] = {}

    def get(self, ref: Any, color: bool) -> np.ndarray:
        key = (ref.key, color)
        if key not in self.store:
            img = ref.load(color=color)
            img.setflags(write=False)
            self.store[key] = img
        return self.store[key]


def condition_pairs(args: Any, conditions: Any) -> Any:
    """Per condition (``clean`` or ``NAME-SEVERITY``, e.g. ``night-0.9``): the condition, the pairs of ``args.dataset``
    (``args.protocol``) with ground truth rendered under it (live image only, condition seed 0), at most
    ``args.limit``, and its folder under ``args.out`` (created): the ``members`` step of the screens."""
    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition

    base = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    for cond in conditions:
        name, _, severity = cond.rpartition("-")
        seed = getattr(args, "condition_seed", 0)  # the screens' renditions are seed 0's unless a step asks
        dataset = base if cond == "clean" else with_condition(base, name, severity=float(severity), seed=seed)
        folder = args.out / cond
        folder.mkdir(parents=True, exist_ok=True)
        yield cond, [p for p in dataset.pairs if p.gt_shift is not None][: args.limit], folder


def members_step(sub: Any) -> Any:
    """The ``members`` step's parser, with the arguments :func:`condition_pairs` reads (a screen adds its own)."""
    step = sub.add_parser("members")
    step.add_argument("dataset", type=Path)
    step.add_argument("--protocol", default=None)
    step.add_argument("--out", type=Path, required=True)
    step.add_argument("--limit", type=int, default=None)
    return step


def run_one(spec: str, pairs: list[Any], disk: DiskCache | None, images: Images) -> dict[str, Any]:
    aligner = make_method(spec)
    config = json.loads(json.dumps(aligner.config(), default=str))
    prepared: dict[str, Any] = {}
    ms: dict[str, float] = {}

    def prep(ref: Any) -> Any:
        if ref.key not in prepared:
            img = images.get(ref, aligner.color)
            entry = disk.entry(config, img) if disk is not None else None
            stored = disk.load(entry) if entry is not None else None
            if isinstance(stored, PreparedImage):
                prepared[ref.key], ms[ref.key] = stored.value, stored.ms
            else:
                start = time.perf_counter()
                value = aligner.prepare(img)
                ms[ref.key] = (time.perf_counter() - start) * 1000
                prepared[ref.key] = value
                if entry is not None:
                    disk.store(entry, PreparedImage(value, ms[ref.key]), config)
        return prepared[ref.key]

    rows = {}
    for pair in pairs:
        a, b = prep(pair.map_image), prep(pair.live_image)
        start = time.perf_counter()
        est = aligner.compare(a, b)
        compare_ms = (time.perf_counter() - start) * 1000
        row = compact(est)
        row.update(gt=pair.gt_shift, ms=ms[pair.map_image.key] + ms[pair.live_image.key] + compare_ms)
        row["live_ms"] = ms[pair.live_image.key]
        rows[pair.id] = row
    return {"spec": spec, "rows": rows}


def fail_rate(rows: dict[str, Any]) -> float:
    from common import is_failure

    fails = [is_failure(r["shift"], r["gt"], THRESHOLD) for r in rows.values()]
    return 100.0 * float(np.mean(fails))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--protocol", default=None)
    parser.add_argument("--condition", action="append", default=[])
    parser.add_argument("--severity", type=float, default=0.9)
    parser.add_argument("-m", "--method", action="append", default=[])
    parser.add_argument("--cache", default=None)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--pairs", type=Path, default=None, help="JSON list of clean pair ids: only those (and their renditions)")
    args = parser.parse_args()
    set_up_evaluation_process(1)
    options = {"protocol": args.protocol} if args.protocol else {}
    base = open_dataset(args.dataset, **options)
    disk = DiskCache(args.cache) if args.cache else None
    wanted = set(json.loads(args.pairs.read_text())) if args.pairs else None
    for cond in args.condition or ["clean"]:
        ds = base if cond == "clean" else with_condition(base, cond, severity=args.severity)
        pairs = [p for p in ds.pairs if p.gt_shift is not None and (wanted is None or p.id.split("@")[0] in wanted)][: args.limit]
        folder = args.out / (cond if cond == "clean" else f"{cond}-{args.severity:g}")
        folder.mkdir(parents=True, exist_ok=True)
        images = Images()
        for spec in args.method:
            path = folder / f"{slug(spec)}.pkl"
            if not path.exists():
                start = time.time()
                result = run_one(spec, pairs, disk, images)
                result["seconds"] = time.time() - start
                tmp = path.with_suffix(".tmp")
                tmp.write_bytes(pickle.dumps(result))
                tmp.replace(path)
            result = pickle.loads(path.read_bytes())
            rows = result["rows"]
            live_ms = np.median([r.get("live_ms", 0.0) for r in rows.values()])
            print(
                f"{folder.name:>16} {spec:<60} fail {fail_rate(rows):5.1f} % n={len(rows)} live-prep {live_ms:6.0f} ms",
                flush=True,
            )


if __name__ == "__main__":
    main()
