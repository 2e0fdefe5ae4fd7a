"""What ``snn-xfeat:template=both`` costs against the default ``template=map``, per pair (issue 21).

The template changes only the comparison (a second grouped 1-D correlation), so both are timed on the same prepared
images, interleaved pair by pair (a load spike hits both): the comparison alone and the whole pair (both images
prepared, then compared). One thread; medians of every pair x repeat; ratios from the same run.

    OMP_NUM_THREADS=1 python benchmarks/template_cost.py --repeat 5 --json docs/results/bench-template-cost.json
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import finish, machine, pin, timed

VARIANTS = ("snn-xfeat", "snn-xfeat:template=both")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json")
    args = parser.parse_args()
    pin()
    from tralign.datasets import open_dataset, sample_path
    from tralign.methods import make_method

    started = machine()
    pairs = [p.load() for p in open_dataset(sample_path())]
    aligners = {spec: make_method(spec) for spec in VARIANTS}
    for aligner in aligners.values():  # warm-up: model load, first-call allocations
        aligner.align(*pairs[0])
    compare_ms: dict[str, list[float]] = {spec: [] for spec in VARIANTS}
    pair_ms: dict[str, list[float]] = {spec: [] for spec in VARIANTS}
    for _ in range(args.repeat):
        for map_img, live_img in pairs:
            prepared = aligners[VARIANTS[0]].prepare(map_img), aligners[VARIANTS[0]].prepare(live_img)
            for spec, aligner in aligners.items():
                compare_ms[spec].append(timed(lambda a=aligner, pp=prepared: a.compare(*pp))[1])
                pair_ms[spec].append(timed(lambda a=aligner, m=map_img, v=live_img: a.compare(a.prepare(m), a.prepare(v)))[1])
    base_compare, base_pair = statistics.median(compare_ms[VARIANTS[0]]), statistics.median(pair_ms[VARIANTS[0]])
    rows: list[dict[str, Any]] = []
    for spec in VARIANTS:
        c, p = statistics.median(compare_ms[spec]), statistics.median(pair_ms[spec])
        rows.append(
            {
                "method": spec,
                "compare ms (median)": round(c, 2),
                "compare x default": round(c / base_compare, 2),
                "pair ms (median)": round(p, 1),
                "pair x default": round(p / base_pair, 2),
                "samples": len(compare_ms[spec]),
            }
        )
        print(rows[-1])
    finish("template_cost", {"pairs": len(pairs), "repeat": args.repeat, "rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
