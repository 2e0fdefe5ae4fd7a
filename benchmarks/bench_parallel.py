"""Parallel runs: ``--jobs 2`` vs ``--jobs 1``, and ``--dask local`` vs the pool (or serial run) with as many workers.

    python benchmarks/bench_parallel.py [--quick] [--method grief-star-brief] [--json docs/results/bench-parallel.json]

Whole ``evaluate`` runs on Michigan (all-pairs; ``--quick``: places 1-2), each into a fresh
run folder and **in a fresh process** (as a user's command runs: the pool's or the cluster's
start-up is paid every time, and no variant inherits another's threads), the variants
interleaved and repeated; the time is that of the ``evaluate`` call, imports excluded (Dask's
``import distributed``, which only its variant pays, is timed apart: ``import_s``, and
``with_import_vs_same_jobs`` counts it in). Wall-clock medians and their ratios. Also checks that every
variant produced the same estimates as the serial run, and records how the pool or the local
cluster started its workers (fork / forkserver / spawn). The speed-up can only approach 2x on two idle cores:
record and read the load average with the numbers.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, machine, median, need_data, pin, table

VARIANTS = {
    "jobs=1": {"jobs": 1},
    "jobs=2": {"jobs": 2},
    "dask local x2": {"jobs": 2, "dask": "local"},
    "dask local x1": {"jobs": 1, "dask": "local"},
}
#: what each variant is compared with: the same number of workers without Dask. One Dask
#: worker leaves the second core to the scheduler, nannies and client, which two workers share
#: their cores with: the pair of ratios separates Dask's own cost from that contention.
SAME_JOBS = {"jobs=1": "jobs=1", "jobs=2": "jobs=2", "dask local x2": "jobs=2", "dask local x1": "jobs=1"}


def child(variant: str, quick: bool, method: str, out: str) -> None:
    pin()
    from tralign.datasets import open_dataset
    from tralign.evaluation.executors import start_method
    from tralign.evaluation.runner import evaluate

    ds = open_dataset(DATA / "michigan")
    if quick:
        ds = replace(ds, pairs=[p for p in ds.pairs if p.position in (1, 2)])
    started_as = start_method(1) if variant != "jobs=1" else ""  # how the pool or the local cluster is about to start its workers
    import_s = 0.0
    if "dask" in VARIANTS[variant]:  # an import, excluded as all imports are; timed and reported on its own
        start = time.perf_counter()
        import distributed  # noqa: F401

        import_s = time.perf_counter() - start
    start = time.perf_counter()
    evaluate([ds], [method], out, **VARIANTS[variant])
    seconds = time.perf_counter() - start
    print(json.dumps({"seconds": seconds, "import_s": import_s, "pairs": len(ds), "start_method": started_as}))


def run(quick: bool, method: str, repeat: int) -> dict[str, Any]:
    from tralign.evaluation.runner import load_results

    seconds: dict[str, list[float]] = {v: [] for v in VARIANTS}
    imports: dict[str, list[float]] = {v: [] for v in VARIANTS}
    same: dict[str, bool] = {}
    how: dict[str, str] = {}
    n_pairs = 0
    with tempfile.TemporaryDirectory() as tmp:
        reference = None
        for rep in range(repeat):
            for name in VARIANTS:
                out = Path(tmp) / f"{name}-{rep}".replace(" ", "_")
                cmd = [sys.executable, __file__, "--child", name, "--method", method, "--out", str(out)] + (
                    ["--quick"] if quick else []
                )
                done = subprocess.run(cmd, capture_output=True, text=True, check=False)
                if done.returncode != 0:
                    raise SystemExit(f"{name}: child failed\n{done.stderr[-2000:]}")
                result = json.loads(done.stdout.strip().splitlines()[-1])
                seconds[name].append(result["seconds"])
                imports[name].append(result["import_s"])
                n_pairs = result["pairs"]
                how[name] = result["start_method"]
                est = load_results(out).sort_values("pair_id")[["pair_id", "status", "estimate"]].reset_index(drop=True)
                reference = est if reference is None else reference
                same[name] = same.get(name, True) and est.equals(reference)
    rows = []
    base = median(seconds["jobs=1"])
    for name in VARIANTS:
        s, imported, same_jobs = median(seconds[name]), median(imports[name]), median(seconds[SAME_JOBS[name]])
        rows.append(
            {
                "variant": name,
                "median_s": s,
                "speedup_vs_jobs1": base / s,
                "vs_same_jobs": s / same_jobs,
                "import_s": imported,
                "with_import_vs_same_jobs": (s + imported) / same_jobs,
                "same_results": same[name],
                "workers_start": how[name],
                "samples_s": [round(x, 2) for x in seconds[name]],
            }
        )
    return {"method": method, "pairs": n_pairs, "repeat": repeat, "quick": quick, "rows": rows}


def make_parser() -> argparse.ArgumentParser:
    """The options (``tralign bench all`` hands each script the ones it takes)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Michigan places 1-2 (132 pairs)")
    parser.add_argument("--method", default="grief-star-brief")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = make_parser().parse_args(argv)
    if args.child:
        child(args.child, args.quick, args.method, args.out)
        return {}
    need_data("michigan")
    pin()
    started = machine()
    result = run(args.quick, args.method, args.repeat)
    columns = [
        "variant",
        "median_s",
        "speedup_vs_jobs1",
        "vs_same_jobs",
        "import_s",
        "with_import_vs_same_jobs",
        "same_results",
        "workers_start",
    ]
    print(table(result["rows"], columns))
    print(f"{args.method}, {result['pairs']} pairs, medians of {args.repeat}; load average {started['load_average']}")
    return finish("parallel", result, args.json, started)


if __name__ == "__main__":
    main()
