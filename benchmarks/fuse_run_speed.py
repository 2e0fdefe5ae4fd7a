"""A whole ``tralign evaluate`` of ``fuse`` on Michigan (all 330 pairs, ``--jobs 1``): this checkout
against another installation (the base commit), interleaved.

    python benchmarks/fuse_run_speed.py --base /work/main/.venv/bin/tralign [--repeat 3] [--json docs/results/fuse-run-speed.json]

Each sample is the command as a user runs it (a fresh process, imports and model loading
included, ``--threads 1 --jobs 1``, a new run folder), the variants in turn, ``--repeat``
rounds: the base's ``fuse``, this checkout's ``fuse``, ``fuse:cascade=none`` (all members on
every pair) and ``fuse:xfeat_runtime=torch`` (XFeat in torch eager; ``--skip`` leaves any out). Wall and CPU seconds of the child
(``RUSAGE_CHILDREN``), medians, and each variant's speed-up over the base from the same
rounds. The load average before and after is recorded: on a shared machine read the CPU
seconds and the ratios.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, machine, table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the other installation's tralign executable")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--dataset", default="michigan")
    parser.add_argument("--skip", default="", help="comma-separated variants not to run (not 'base fuse')")
    parser.add_argument("--json")
    args = parser.parse_args()
    this = str(Path(sys.executable).parent / "tralign")
    variants = {"base fuse": (args.base, "fuse"), "fuse": (this, "fuse"), "fuse:cascade=none": (this, "fuse:cascade=none")}
    variants["fuse:xfeat_runtime=torch"] = (this, "fuse:xfeat_runtime=torch")  # this checkout, XFeat in torch eager
    variants = {k: v for k, v in variants.items() if k == "base fuse" or k not in args.skip.split(",")}
    started = machine()
    wall: dict[str, list[float]] = {v: [] for v in variants}
    cpu: dict[str, list[float]] = {v: [] for v in variants}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeat):
            for name, (exe, spec) in variants.items():
                out = Path(tmp) / f"{rep}-{len(wall[name])}-{name.replace(' ', '_').replace(':', '_')}"
                cmd = [exe, "evaluate", str(DATA / args.dataset), "-m", spec, "-o", str(out), "--threads", "1", "--jobs", "1"]
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                start = time.perf_counter()
                done = subprocess.run(cmd, capture_output=True, text=True, check=False)
                wall[name].append(time.perf_counter() - start)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[name].append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
                if done.returncode != 0:
                    raise SystemExit(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    rows: list[dict[str, Any]] = []
    for name in variants:
        rows.append(
            {
                "variant": name,
                "median_s": statistics.median(wall[name]),
                "cpu_s": statistics.median(cpu[name]),
                "speedup_vs_base": statistics.median(wall["base fuse"]) / statistics.median(wall[name]),
                "cpu_speedup_vs_base": statistics.median(cpu["base fuse"]) / statistics.median(cpu[name]),
                "samples_s": [round(x, 1) for x in wall[name]],
            }
        )
    print(table(rows, list(rows[0])))
    finish("fuse-run-speed", {"dataset": args.dataset, "repeat": args.repeat, "rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
