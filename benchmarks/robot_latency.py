"""Per-frame latency of every preset in a robot's loop: map prepared once, one live frame at a time.

Usage: python benchmarks/robot_latency.py [--methods star-brief,...] [--frames 20] [--json out.json]

The bundled real sample (Stromovka summer = map, winter = live) is resized to 768x480 (the
thesis's camera size; the aspect ratio changes, which does not matter for timing). For each
method, each map image is prepared once outside the timing (``Aligner.set_map``); the timed
part is ``Aligner.align(live)``: the live frame's preparation, the comparison and the input
checks. One thread (OpenCV, torch, OMP). Printed: median and p95 ms per frame of wall-clock
time and of this thread's CPU time (on a machine shared with other work the wall time includes
waiting for a core; the CPU time is the frame's own cost on one core), and the ratio of the wall
median to the reference method's, measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

from tralign.api import load_method
from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.runner import pin_threads
from tralign.methods import METHODS

SIZE = (768, 480)  # width, height


def frames(color: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = []
    for pair in open_dataset(sample_path()):
        map_img, live_img = pair.load(color=color)
        pairs.append(
            (cv2.resize(map_img, SIZE, interpolation=cv2.INTER_AREA), cv2.resize(live_img, SIZE, interpolation=cv2.INTER_AREA))
        )
    return pairs


def measure(spec: str, n_frames: int) -> dict[str, float]:
    aligner = load_method(spec)
    pairs = frames(aligner.method.color)
    aligner.set_map(pairs[0][0])
    aligner.align(pairs[0][1])  # warm-up: lazy initialisation, model loading
    wall, cpu = [], []
    for k in range(n_frames):
        map_img, live_img = pairs[k % len(pairs)]
        aligner.set_map(map_img)  # not timed: a robot prepares each map place once
        start, start_cpu = time.perf_counter(), time.thread_time()
        aligner.align(live_img)
        cpu.append((time.thread_time() - start_cpu) * 1000)
        wall.append((time.perf_counter() - start) * 1000)
    return {
        "median_ms": float(np.median(wall)),
        "p95_ms": float(np.percentile(wall, 95)),
        "cpu_median_ms": float(np.median(cpu)),
        "cpu_p95_ms": float(np.percentile(cpu, 95)),
        "frames": n_frames,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS.names()))
    parser.add_argument("--reference", default="star-brief")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--json")
    args = parser.parse_args()
    pin_threads(1)
    started_load = list(os.getloadavg())
    results = {}
    for spec in args.methods.split(","):
        try:
            results[spec] = measure(spec, args.frames)
        except Exception as err:  # a method whose optional dependency is missing is reported, not fatal
            results[spec] = {"error": f"{type(err).__name__}: {err}"}
    ref = results.get(args.reference, {}).get("median_ms")
    print(f"{'method':20s} {'median ms':>10s} {'p95 ms':>8s} {'cpu median':>11s} {'cpu p95':>8s} {'x ' + args.reference:>14s}")
    for spec, r in results.items():
        if "error" in r:
            print(f"{spec:20s} {r['error']}")
            continue
        r["ratio_to_reference"] = r["median_ms"] / ref if ref else None
        ratio = f"{r['ratio_to_reference']:.2f}" if ref else "-"
        print(
            f"{spec:20s} {r['median_ms']:10.1f} {r['p95_ms']:8.1f} {r['cpu_median_ms']:11.1f} {r['cpu_p95_ms']:8.1f} {ratio:>14s}"
        )
    if args.json:
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from common import machine

        # rows and machine as the other benchmarks write them, for the docs' bench-table marker
        rows = [
            {
                "method": spec,
                **{k: r.get(k) for k in ("cpu_median_ms", "cpu_p95_ms", "median_ms", "p95_ms", "ratio_to_reference")},
                "error": r.get("error", ""),
            }
            for spec, r in results.items()
        ]
        described = machine()
        described["load_average_after"] = list(os.getloadavg())
        described["load_average"] = started_load
        meta = {
            "command": "python benchmarks/robot_latency.py "
            + " ".join(f"--{k} {v}" for k, v in vars(args).items() if v and k != "json"),
            "size": f"{SIZE[0]}x{SIZE[1]}",
            "threads": 1,
            "cpu": platform.processor() or platform.machine(),
            "cv2": cv2.__version__,
            "reference": args.reference,
            "load_average": os.getloadavg(),
        }
        with open(args.json, "w") as f:
            json.dump(
                {"benchmark": "robot-latency", "meta": meta, "results": results, "rows": rows, "machine": described}, f, indent=2
            )


if __name__ == "__main__":
    main()
