"""Speed of every aligner on the bundled real sample, one thread, medians and ratios.

Usage: python benchmarks/run.py [--methods sift,orb,...] [--repeat 3] [--json out.json]

Each method aligns every sample pair ``repeat`` times from raw images (per-image work
included, nothing cached), in this one process with OpenCV and torch pinned to one
thread. It prints the median ms per pair and its ratio to the reference method measured
in the same run, since absolute numbers on a shared 2-core box drift from run to run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.runner import pin_threads
from tralign.methods import METHODS, make_method


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS.names()))
    parser.add_argument("--reference", default="sift")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()
    pin_threads(1)
    pairs = [p.load() for p in open_dataset(sample_path())]
    results = {}
    for spec in args.methods.split(","):
        aligner = make_method(spec)
        aligner.align(*pairs[0])  # warm-up: lazy initialisation and model loading
        times = []
        for _ in range(args.repeat):
            for map_img, live_img in pairs:
                start = time.perf_counter()
                aligner.align(map_img, live_img)
                times.append((time.perf_counter() - start) * 1000)
        results[spec] = statistics.median(times)
    ref = results.get(args.reference)
    print(f"{'method':24s} {'median ms/pair':>15s} {'x ' + args.reference:>10s}")
    for spec, ms in results.items():
        ratio = f"{ms / ref:.2f}" if ref else "–"
        print(f"{spec:24s} {ms:15.1f} {ratio:>10s}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"median_ms_per_pair": results, "reference": args.reference, "threads": 1}, f, indent=2)


if __name__ == "__main__":
    main()
