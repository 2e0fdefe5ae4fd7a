"""tralign vs the GRIEF evaluation tool's work (gestom/GRIEF tools/match_all.cpp, re-implemented
here with the same OpenCV calls), and vs a bare OpenCV loop doing tralign's own detections
and matches.

    python benchmarks/bench_grief.py [--quick] [--n 1600] [--json docs/results/bench-grief.json]

Per image and per pair, on Michigan (all-pairs protocol), one thread:

* ``grief``: the tool's way. Detect with zero thresholds, sort by response, describe *every*
  keypoint, keep the first N rows; per pair brute-force 2-NN both ways with ties rejected,
  mutual check, ``|dy| < 100``, a 20-px histogram at 20 offsets.
* ``bare``: what a user would write with OpenCV for tralign's pipeline: the same detection,
  describing only the kept N, ``BFMatcher.knnMatch`` forward plus ``match`` backward, the
  same vote (numpy). Same detections and matches as tralign (checked: same estimates).
* ``tralign``: ``aligner.prepare`` / ``aligner.compare`` of ``grief-usift`` / ``grief-star-brief``.

Variants run interleaved per image and per pair, so load spikes hit all three.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, machine, median, need_data, pin, table, timed

from tralign.datasets import open_dataset
from tralign.images import load_image
from tralign.methods import make_method
from tralign.methods.peaks import vote_histogram

SPECS = {"sift": "grief-usift", "star-brief": "grief-star-brief"}


def _detector(kind: str) -> Any:
    if kind == "sift":
        return cv2.SIFT_create(nfeatures=0, contrastThreshold=1e-6), cv2.SIFT_create(), cv2.NORM_L2
    star = cv2.xfeatures2d.StarDetector_create(maxSize=45, responseThreshold=0)
    return star, cv2.xfeatures2d.BriefDescriptorExtractor_create(32), cv2.NORM_HAMMING


def _upright_by_response(kps: Any) -> list[Any]:
    kps = sorted(kps, key=lambda k: -k.response)
    for kp in kps:
        kp.angle = 0.0  # upright (the tool sets -1; 0 keeps the descriptors equal to tralign's)
    return kps


def grief_prepare(kind: str, gray: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    detector, extractor, _ = _detector(kind)
    kps = _upright_by_response(detector.detect(gray, None))
    kps, desc = extractor.compute(gray, kps)  # every keypoint, as the tool does
    xy = np.array([k.pt for k in kps[:n]], np.float64)
    return xy, desc[:n]


def bare_prepare(kind: str, gray: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    detector, extractor, _ = _detector(kind)
    kps = _upright_by_response(detector.detect(gray, None))
    kps, desc = extractor.compute(gray, kps[:n])
    order = np.argsort([-k.response for k in kps], kind="stable")[:n]
    return np.array([kps[i].pt for i in order], np.float64), desc[order]


def _vote(dx: np.ndarray) -> float | None:
    return vote_histogram(dx, 20.0, 1000.0, n_offsets=20).shift if len(dx) else None


def grief_compare(kind: str, a: tuple, b: tuple) -> float | None:
    matcher = cv2.BFMatcher(_detector(kind)[2])
    fwd = matcher.knnMatch(a[1], b[1], k=2)
    bwd = matcher.knnMatch(b[1], a[1], k=2)
    back = {m[0].queryIdx: m[0].trainIdx for m in bwd if len(m) > 1 and m[0].distance < m[1].distance}
    pairs = [
        (m[0].queryIdx, m[0].trainIdx)
        for m in fwd
        if len(m) > 1 and m[0].distance < m[1].distance and back.get(m[0].trainIdx) == m[0].queryIdx
    ]
    if not pairs:
        return None
    i, j = np.array(pairs).T
    d = b[0][j] - a[0][i]
    return _vote(d[np.abs(d[:, 1]) < 100, 0])


def bare_compare(kind: str, a: tuple, b: tuple) -> float | None:
    matcher = cv2.BFMatcher(_detector(kind)[2])
    fwd = [m for m in matcher.knnMatch(a[1], b[1], k=2) if len(m) < 2 or m[0].distance < m[1].distance]
    back = {m.queryIdx: m.trainIdx for m in matcher.match(b[1], a[1])}
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in fwd if back.get(m[0].trainIdx) == m[0].queryIdx]
    if not pairs:
        return None
    i, j = np.array(pairs).T
    d = b[0][j] - a[0][i]
    return _vote(d[np.abs(d[:, 1]) < 100, 0])


def run(quick: bool, n: int, repeat: int, places: list[int] | None = None) -> dict[str, Any]:
    ds = open_dataset(DATA / "michigan")
    pairs = [p for p in ds.pairs if places is None or p.position in places]
    if quick:
        pairs = [p for p in pairs if p.position == 1][:20]
    images = sorted({r.path for p in pairs for r in (p.map_image, p.live_image)})
    grays = {path: load_image(path) for path in images}
    rows, raw = [], {}
    for kind, spec in SPECS.items():
        aligner = make_method(f"{spec}:n_features={n}")
        variants = {
            "grief": (lambda g, k=kind: grief_prepare(k, g, n), lambda a, b, k=kind: grief_compare(k, a, b)),
            "bare": (lambda g, k=kind: bare_prepare(k, g, n), lambda a, b, k=kind: bare_compare(k, a, b)),
            "tralign": (aligner.prepare, lambda a, b, al=aligner: al.compare(a, b).shift),
        }
        prep_ms: dict[str, list[float]] = {v: [] for v in variants}
        pair_ms: dict[str, list[float]] = {v: [] for v in variants}
        estimates: dict[str, list[float | None]] = {v: [] for v in variants}
        prepared: dict[str, dict[Path, Any]] = {v: {} for v in variants}
        for rep in range(repeat):
            for path in images:
                for v, (prep, _) in variants.items():
                    prepared[v][path], ms = timed(lambda prep=prep, path=path: prep(grays[path]))
                    prep_ms[v].append(ms)
            for pair in pairs:
                for v, (_, comp) in variants.items():
                    done = prepared[v]
                    est, ms = timed(
                        lambda comp=comp, done=done, pair=pair: comp(done[pair.map_image.path], done[pair.live_image.path])
                    )
                    pair_ms[v].append(ms)
                    if rep == 0:
                        estimates[v].append(est)
        for v in variants:
            img, pair = median(prep_ms[v]), median(pair_ms[v])
            # The whole all-pairs run as the tool does it: every image once, every pair once.
            total_s = (len(images) * img + len(pairs) * pair) / 1000
            agree = sum(
                1
                for a, b in zip(estimates[v], estimates["tralign"], strict=False)
                if a == b or (a is not None and b is not None and abs(a - b) < 1e-9)
            )
            rows.append(
                {
                    "features": kind,
                    "variant": v,
                    "N": n,
                    "ms_per_image": img,
                    "ms_per_pair": pair,
                    "run_s": total_s,
                    "same_estimate_as_tralign": f"{agree}/{len(pairs)}",
                }
            )
        ref = {r["variant"]: r for r in rows if r["features"] == kind}
        for r in rows:
            if r["features"] == kind:
                r["tralign_speedup"] = r["run_s"] / ref["tralign"]["run_s"]
        raw[kind] = {"prepare_ms": prep_ms, "pair_ms": pair_ms}
    return {"n_images": len(images), "n_pairs": len(pairs), "repeat": repeat, "quick": quick, "places": places, "rows": rows}


def make_parser() -> argparse.ArgumentParser:
    """The options (``tralign bench all`` hands each script the ones it takes)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="place 1 only (20 pairs)")
    parser.add_argument("--n", type=int, default=1600)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--places", help="comma-separated Michigan places (default: all 5, 330 pairs)")
    parser.add_argument("--json")
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = make_parser().parse_args(argv)
    need_data("michigan")
    pin()
    started = machine()
    places = [int(p) for p in args.places.split(",")] if args.places else None
    result = run(args.quick, args.n, args.repeat, places)
    print(
        table(
            result["rows"],
            ["features", "variant", "N", "ms_per_image", "ms_per_pair", "run_s", "tralign_speedup", "same_estimate_as_tralign"],
        )
    )
    print(
        f"{result['n_images']} images, {result['n_pairs']} pairs, medians of {args.repeat} repeats; "
        f"load average {started['load_average']}"
    )
    return finish("grief", result, args.json, started)


if __name__ == "__main__":
    main()
