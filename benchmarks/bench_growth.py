"""Growth with the number of pairs: time per pair and peak memory, 1,000 to 100,000 pairs.

    python benchmarks/bench_growth.py [--quick] [--sizes 1000,10000,100000] [--method phase-correlation]
                                      [--json docs/results/bench-growth.json]

Known-shift pairs (crops of Michigan's images at known offsets; every image reference gets
its own seed, which is part of its cache key, so no two pairs share a prepared image even
where random crops coincide, and everything passes through the bounded cache; the data set
makes each pair when it is read, as ``known_shift_pairs`` does, so the caller holds no list of
100,000 pairs) are evaluated
by ``tralign.evaluation.runner.evaluate`` in a fresh process per size; the parent reads the
child's peak RSS from ``wait4``. Time should grow linearly (constant ms per pair) and peak
RSS stay flat (within 20 %). ``--quick``: 200 and 1,000 pairs.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, machine, need_data, pin, table


class Seeded(Sequence):
    """The first ``n`` pairs of ``pairs``, each image reference with a seed of its own (made on
    access, like the pairs themselves): 60 images hold ~500 crop positions each, so at 100,000
    pairs crops would repeat, and their prepared images would be reused from the cache."""

    def __init__(self, pairs: Sequence, n: int):
        self.pairs, self.n = pairs, min(n, len(pairs))

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.n))]
        if not -self.n <= i < self.n:
            raise IndexError(i)
        i %= self.n
        p = self.pairs[i]
        return replace(p, map_image=replace(p.map_image, seed=2 * i + 1), live_image=replace(p.live_image, seed=2 * i + 2))


def child(n: int, method: str, out: str, memory_mb: int) -> None:
    pin()
    from tralign.datasets.synthetic import known_shift_pairs
    from tralign.evaluation.runner import evaluate

    images = sorted((DATA / "michigan" / "images").glob("*.jpg"))
    per_image = -(-n // len(images))
    ds = known_shift_pairs(images, crop_width=0.5, pairs_per_image=per_image, name="growth")
    ds = replace(ds, pairs=Seeded(ds.pairs, n))
    dataset_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # imports + the data set
    start = time.perf_counter()
    report = evaluate([ds], [method], out, flush_seconds=5.0, memory_bytes=memory_mb << 20)
    seconds = time.perf_counter() - start
    print(
        json.dumps(
            {
                "pairs": report.attempted,
                "seconds": seconds,
                "cache_peak_mb": report.cache.memory_peak_bytes / 2**20,
                "rss_before_run_mb": dataset_mb,
            }
        )
    )


def run(sizes: list[int], method: str, memory_mb: int) -> dict[str, Any]:
    rows = []
    for n in sizes:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                sys.executable,
                __file__,
                "--child",
                str(n),
                "--method",
                method,
                "--out",
                f"{tmp}/run",
                "--memory-mb",
                str(memory_mb),
            ]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
            stdout = proc.stdout.read() if proc.stdout else ""
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode != 0:
                raise SystemExit(f"{n} pairs: child failed with {proc.returncode}")
            result = json.loads(stdout.strip().splitlines()[-1])
            rows.append(
                {
                    "pairs": n,
                    "seconds": result["seconds"],
                    "ms_per_pair": 1000 * result["seconds"] / n,
                    "peak_rss_mb": usage.ru_maxrss / 1024,
                    "cache_peak_mb": result["cache_peak_mb"],
                    "rss_before_run_mb": result["rss_before_run_mb"],
                    "run_adds_mb": usage.ru_maxrss / 1024 - result["rss_before_run_mb"],
                }
            )
            print(f"  {n} pairs: {result['seconds']:.1f} s, peak RSS {usage.ru_maxrss / 1024:.0f} MB", file=sys.stderr)
    first = rows[0]
    for r in rows:
        r["rss_vs_smallest"] = r["peak_rss_mb"] / first["peak_rss_mb"]
        r["ms_per_pair_vs_smallest"] = r["ms_per_pair"] / first["ms_per_pair"]
        r["run_adds_vs_smallest"] = r["run_adds_mb"] / first["run_adds_mb"]
    return {"method": method, "memory_mb": memory_mb, "rows": rows}


def make_parser() -> argparse.ArgumentParser:
    """The options (``tralign bench all`` hands each script the ones it takes)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--sizes", default="1000,10000")
    parser.add_argument("--method", default="phase-correlation")
    parser.add_argument("--memory-mb", type=int, default=256)
    parser.add_argument("--json")
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> dict[str, Any] | None:
    args = make_parser().parse_args(argv)
    if args.child:
        child(args.child, args.method, args.out, args.memory_mb)
        return None
    need_data("michigan")
    started = machine()
    sizes = [200, 1000] if args.quick else [int(s) for s in args.sizes.split(",")]
    result = run(sizes, args.method, args.memory_mb)
    print(
        table(
            result["rows"],
            [
                "pairs",
                "seconds",
                "ms_per_pair",
                "ms_per_pair_vs_smallest",
                "peak_rss_mb",
                "rss_vs_smallest",
                "rss_before_run_mb",
                "run_adds_mb",
                "run_adds_vs_smallest",
                "cache_peak_mb",
            ],
        )
    )
    print(f"{args.method}, in-memory cache bound {args.memory_mb} MB; load average {started['load_average']}")
    return finish("growth", result, args.json, started)


if __name__ == "__main__":
    main()
