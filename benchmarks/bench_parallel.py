"""Parallel runs: ``--jobs 2`` vs ``--jobs 1``, and ``--dask local`` (2 workers) vs the pool.

    python benchmarks/bench_parallel.py [--quick] [--method grief-star-brief] [--json docs/results/bench-parallel.json]

Whole ``evaluate`` runs on Michigan (all-pairs; ``--quick``: places 1-2), each into a fresh
run folder, the variants interleaved and repeated; wall-clock medians and their ratios. Also
checks that every variant produced the same estimates as the serial run. The speed-up can
only approach 2x on two idle cores: record and read the load average with the numbers.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, machine, median, pin, table  # noqa: E402

from tralign.datasets import open_dataset  # noqa: E402
from tralign.evaluation.runner import evaluate, load_results  # noqa: E402

VARIANTS = {"jobs=1": {"jobs": 1}, "jobs=2": {"jobs": 2}, "dask local x2": {"jobs": 2, "dask": "local"}}


def run(quick: bool, method: str, repeat: int) -> dict[str, Any]:
    ds = open_dataset(DATA / "michigan")
    if quick:
        ds = replace(ds, pairs=[p for p in ds.pairs if p.position in (1, 2)])
    seconds: dict[str, list[float]] = {v: [] for v in VARIANTS}
    same: dict[str, bool] = {}
    with tempfile.TemporaryDirectory() as tmp:
        reference = None
        for rep in range(repeat):
            for name, options in VARIANTS.items():
                out = Path(tmp) / f"{name}-{rep}".replace(" ", "_")
                start = time.perf_counter()
                evaluate([ds], [method], out, **options)
                seconds[name].append(time.perf_counter() - start)
                est = load_results(out).sort_values("pair_id")[["pair_id", "status", "estimate"]].reset_index(drop=True)
                reference = est if reference is None else reference
                same[name] = same.get(name, True) and est.equals(reference)
    rows = []
    base = median(seconds["jobs=1"])
    pool = median(seconds["jobs=2"])
    for name in VARIANTS:
        s = median(seconds[name])
        rows.append({"variant": name, "median_s": s, "speedup_vs_jobs1": base / s, "time_vs_pool": s / pool,
                     "same_results": same[name], "samples_s": [round(x, 2) for x in seconds[name]]})
    return {"method": method, "pairs": len(ds), "repeat": repeat, "quick": quick, "rows": rows}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Michigan places 1-2 (132 pairs)")
    parser.add_argument("--method", default="grief-star-brief")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args(argv)
    pin()
    started = machine()
    result = run(args.quick, args.method, args.repeat)
    print(table(result["rows"], ["variant", "median_s", "speedup_vs_jobs1", "time_vs_pool", "same_results"]))
    print(f"{args.method}, {result['pairs']} pairs, medians of {args.repeat}; load average {started['load_average']}")
    return finish("parallel", result, args.json, started)


if __name__ == "__main__":
    main()
