"""Start-up time of the command line: ``tralign --help``, ``tralign list``, ``tralign doctor`` and
a re-run of ``tralign evaluate`` with nothing left to do (the bundled sample, ``sift``).

Usage: python benchmarks/cli_startup.py [--repeat 5] [--baseline OTHER_TRALIGN] [--json docs/results/bench-cli-startup.json]

Each command runs as a user runs it, a fresh process of the ``tralign`` script beside this
Python (imports included), one thread, output discarded. One untimed run of each command comes
first (it writes the bytecode caches and, for the re-run, the results that make it a re-run);
``PYTHONDONTWRITEBYTECODE`` is left out of the commands' environment so that it can, as it
does for a user (the development sessions here set it, and each start then compiled every
tralign module again).
Medians of wall and CPU seconds over ``repeat`` runs are reported; CPU seconds are the steadier
on a shared machine. ``--baseline`` names another installation's ``tralign`` (e.g. one built
from an older commit): its commands run interleaved with these, and the ratios are this /
baseline from the same run. The load average before and after is recorded with the numbers.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import finish, machine, median, table

SAMPLE = Path(__file__).resolve().parents[1] / "src" / "tralign" / "datasets" / "sample" / "stromovka"
COMMANDS = {
    "help": ["--help"],
    "list": ["list"],
    "doctor": ["doctor", "--json"],  # exits 1 when an optional package is missing: still a full run
    "rerun": ["evaluate", str(SAMPLE), "-m", "sift", "-q", "-o"],  # + the run folder
}


#: as a user runs it: one thread, and bytecode caches written (and so read) as usual
ENVIRONMENT = {**{k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}, "OMP_NUM_THREADS": "1"}


def run_once(exe: str, args: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one process (the CPU of its children included)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([exe, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=ENVIRONMENT)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise SystemExit(f"{exe} {' '.join(args)} failed ({done.returncode}): {done.stderr.decode()[-500:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--baseline", help="another installation's tralign script, run interleaved")
    parser.add_argument("--baseline-label", default="baseline", help="what the baseline is (e.g. its commit), for the JSON")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    started = machine()
    variants = {"this": str(Path(sys.executable).with_name("tralign"))}
    if args.baseline:
        variants["baseline"] = args.baseline
    samples: dict[tuple[str, str], list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory(prefix="tralign-startup-") as tmp:
        commands = {
            (v, c): COMMANDS[c] + ([str(Path(tmp) / f"run-{v}")] if c == "rerun" else []) for v in variants for c in COMMANDS
        }
        for (variant, _command), argv in commands.items():  # untimed: bytecode, and the run a re-run finds done
            run_once(variants[variant], argv)
        for _ in range(args.repeat):
            for (variant, command), argv in commands.items():  # interleaved: a load spike hits every variant
                samples.setdefault((variant, command), []).append(run_once(variants[variant], argv))
    rows: list[dict[str, Any]] = []
    for command in COMMANDS:
        row: dict[str, Any] = {
            "command": f"tralign {' '.join(COMMANDS[command][:1])}" + (" (nothing to do)" if command == "rerun" else "")
        }
        for variant in variants:
            runs = samples[(variant, command)]
            row[f"{variant}_wall_s"] = median([w for w, _ in runs])
            row[f"{variant}_cpu_s"] = median([c for _, c in runs])
        if args.baseline:
            row["wall_ratio"] = row["this_wall_s"] / row["baseline_wall_s"]
            row["cpu_ratio"] = row["this_cpu_s"] / row["baseline_cpu_s"]
        rows.append(row)
    columns = ["command", *(f"{v}_{k}" for v in variants for k in ("wall_s", "cpu_s"))] + (
        ["wall_ratio", "cpu_ratio"] if args.baseline else []
    )
    print(table(rows, columns))
    finish(
        "cli_startup",
        {
            "repeat": args.repeat,
            "bytecode_cache": "written by the untimed first run (PYTHONDONTWRITEBYTECODE unset for the commands)",
            "baseline": args.baseline_label if args.baseline else None,
            "rows": rows,
            "samples": {f"{v}:{c}": s for (v, c), s in samples.items()},
        },
        args.json,
        started,
    )


if __name__ == "__main__":
    main()
