"""Speed of every aligner on the bundled real sample, one thread, medians and ratios.

Usage: python benchmarks/run.py [--quick] [--methods sift,orb,...] [--reference sift] [--repeat 3] [--json out.json]

Each method aligns every sample pair ``repeat`` times from raw images (per-image work
included, nothing cached), in this one process with OpenCV and torch pinned to one
thread. It prints the median ms per pair and its ratio to the reference method measured
in the same run, since absolute numbers on a shared 2-core box drift from run to run.
``--quick`` (``make bench QUICK=1``): the README's methods (QUICK_METHODS), one repetition.
The JSON holds the medians, the reference and the machine (CPU, cores, load average before
and after), as the other benchmarks' do.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import finish, machine

from tralign.datasets import open_dataset, sample_path
from tralign.errors import TralignError
from tralign.evaluation.runner import pin_threads
from tralign.methods import METHODS, make_method

#: the methods of the README's table (its bench=results/bench-choose.json), a few minutes in all
QUICK_METHODS = "fuse,grief-xfeat:scale=0.5,snn-xfeat,grief-star-brief,star-brief,ncc,sift"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=f"--methods {QUICK_METHODS} --repeat 1 unless given")
    parser.add_argument("--methods", help="comma-separated method specs (default: every registered method)")
    parser.add_argument("--reference", default="sift")
    parser.add_argument("--repeat", type=int, help="passes over the sample pairs (default 3, --quick 1)")
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    repeat = args.repeat if args.repeat is not None else 1 if args.quick else 3
    if repeat < 1:
        parser.error("--repeat must be at least 1")
    pin_threads(1)
    specs = (args.methods or (QUICK_METHODS if args.quick else ",".join(METHODS.names()))).split(",")
    # Every spec is made before any is timed: a typo in the last one used to end the run after all the others.
    try:
        aligners = {spec: make_method(spec) for spec in specs}
    except TralignError as err:
        parser.error(str(err))
    started = machine()
    pairs = [p.load() for p in open_dataset(sample_path())]
    results = {}
    for spec, aligner in aligners.items():
        aligner.align(*pairs[0])  # warm-up: lazy initialisation and model loading
        times = []
        for _ in range(repeat):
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
    print(f"{len(pairs)} sample pairs, {repeat} repetition(s); load average {started['load_average']}")
    record = {"median_ms_per_pair": results, "reference": args.reference, "threads": 1, "repeat": repeat}
    return finish("run", {**record, "pairs": len(pairs), "quick": args.quick}, args.json, started)


if __name__ == "__main__":
    main()
