"""ms per live frame of ``fuse`` and of ``fuse`` with ``&reblur`` members, interleaved in one process (docs/reblur.md).

    python benchmarks/reblur_cost.py ../shared/data/stromovka --condition motion-blur:0.9 --condition clean --pairs 20 \
        -m fuse -m 'fuse:members=grief-star-brief&reblur:min_length=9|grief-xfeat:scale=0.5|snn-xfeat&reblur:min_length=9' \
        --out docs/results/reblur-fuse-cost.json

The robot's loop: each map image prepared beforehand; per frame ``compare(map_prep, prepare(live))``, timed, the
methods in turn on every frame (one thread). Medians over the first ``--pairs`` pairs of each condition, and each
method's ratio to the first one.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tralign.datasets import open_dataset
from tralign.datasets.conditions import with_condition
from tralign.evaluation.executors import set_up_evaluation_process
from tralign.methods import make_method


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--condition", action="append", default=[], help="clean or NAME:SEVERITY")
    parser.add_argument("-m", "--method", action="append", required=True)
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    set_up_evaluation_process(1)
    methods = [make_method(spec) for spec in args.method]
    base = open_dataset(args.dataset)
    rows = []
    for cond in args.condition or ["clean"]:
        name, _, sev = cond.partition(":")
        ds = base if name == "clean" else with_condition(base, name, severity=float(sev))
        pairs = [p for p in ds.pairs if p.gt_shift is not None][: args.pairs]
        ms: list[list[float]] = [[] for _ in methods]
        for pair in pairs:
            map_img, live_img = pair.load(False)
            for i, method in enumerate(methods):
                map_prep = method.prepare(map_img)
                start = time.perf_counter()
                method.compare(map_prep, method.prepare(live_img))
                ms[i].append((time.perf_counter() - start) * 1000)
        first = float(np.median(ms[0]))
        for spec, values in zip(args.method, ms, strict=True):
            label = spec.replace("|", " / ")  # a markdown table cell cannot hold "|"
            median = float(np.median(values))
            rows.append({"condition": cond, "method": label, "frames": len(values), "ms per frame": round(median, 1),
                         "ratio": round(median / first, 2)})  # fmt: skip
            print(rows[-1], flush=True)
    args.out.write_text(json.dumps({"benchmark": "reblur-fuse-cost", "methods": args.method, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
