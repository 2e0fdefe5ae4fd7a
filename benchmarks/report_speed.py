"""Cost of ``tralign report`` against ``tralign summary`` on a synthetic 5,000-pair run folder.

Usage: python benchmarks/report_speed.py [--pairs 1000] [--methods 5] [--repeat 3] [--json out.json]

Writes a run folder of ``methods x pairs`` synthetic results (500 positions of 2 pairs, traversals,
conditions and tags like a real run, some pairs without an estimate), then times in this
one process, pinned to one thread:

* ``summary``: load the run, summarise it, format the terminal table (what the command does);
* ``summary --ci``: the same with bootstrap intervals;
* ``report --no-figures``: every table (with intervals and paired tests) and the page;
* ``report``: the whole report without match views (they re-run methods on images, which a
  synthetic run has none of): tables, the four figures per data set, the page; with
  ``jobs=1``, so that everything runs in this process and its CPU time is all of the cost.

It also runs the same commands as a user does (``tralign summary RUN``, ``tralign report RUN
--no-match-views``, each a fresh process, imports included: ``cli_*``); the report both as it
runs by default (where more than one core is free, the figures are drawn in a second process
beside the tables) and with ``--jobs 1`` (``cli_report_jobs1``: all in one process). A child's
CPU seconds include those of its worker process, which it waits for. The children import the
``tralign`` that this process imports (``PYTHONPATH`` is passed on, and checked), and read their
bytecode from a cache in the temporary folder, written by one untimed run of each command first,
as an installed tralign has its ``.pyc`` files (``PYTHONDONTWRITEBYTECODE`` would otherwise make
every run compile tralign anew). It prints medians over ``repeat`` runs (wall and CPU seconds)
and the ratios report / summary from the same run, since absolute numbers on a shared machine
drift; on a loaded machine CPU seconds are the steadier. The load average (1, 5, 15 minutes)
before and after the run is recorded with the timings. The synthetic errors are random: the
numbers in the tables mean nothing, only their cost does.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import load_results, pin_threads
from tralign.evaluation.store import COLUMNS, RunStore


def synthetic_run(run: Path, n_pairs: int, n_methods: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    rows = []
    for m in range(n_methods):
        scale = 10.0 + 8 * m
        for i in range(n_pairs):
            has = rng.random() > 0.1 * m
            e = float(rng.exponential(scale)) if has else None
            rows.append(
                {c: None for c in COLUMNS}
                | {
                    "dataset": "synthetic",
                    "method": f"method-{m}",
                    "pair_id": f"p{i:05d}",
                    "condition": f"c{i % 12}",
                    "sequence": f"t{i % 10}",
                    "position": i // 2,
                    "tags": "uncertain" if i % 7 == 0 else "",
                    "gt": 0.0,
                    "estimate": e,
                    "abs_error": e,
                    "status": "ok" if has else "no-estimate",
                    "reason": None if has else "few matches",
                    "runtime_ms": float(rng.uniform(5, 50)),
                    "finished_at": float(i),
                }
            )
    store = RunStore(run)
    store.append(rows)
    store.write_meta({"created": "synthetic", "datasets": {}, "invocations": [], "methods": {}})


CPU_TIMES: dict[int, float] = {}


def median_s(fn, repeat: int) -> float:
    """Median wall seconds; the median CPU seconds of the same calls go to ``CPU_TIMES`` (on a
    shared, loaded machine CPU time is the steadier of the two)."""
    times, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    CPU_TIMES[len(CPU_TIMES)] = statistics.median(cpu)
    return statistics.median(times)


def cli_times(run: Path, out: Path, repeat: int) -> dict[str, float | None]:
    """The commands as a user runs them (a fresh process each: imports included), wall and
    CPU seconds of the child, medians over ``repeat``."""
    import resource
    import shutil
    import subprocess
    import sys

    exe = shutil.which("tralign", path=str(Path(sys.executable).parent)) or "tralign"
    env = os.environ.copy()
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(out / "pycache")
    where = subprocess.run(
        [sys.executable, "-c", "import tralign; print(tralign.__file__)"], env=env, capture_output=True, text=True, check=True
    ).stdout.strip()
    import tralign

    if Path(where).resolve() != Path(tralign.__file__).resolve():
        raise SystemExit(f"the child processes would import {where}, not {tralign.__file__}: set PYTHONPATH")
    commands = {
        "cli_summary": [exe, "summary", str(run)],
        "cli_summary_ci": [exe, "summary", str(run), "--ci"],
        "cli_report_tables": [exe, "report", str(run), "-o", str(out / "cli-t"), "--no-match-views", "--no-figures"],
        "cli_report": [exe, "report", str(run), "-o", str(out / "cli"), "--no-match-views"],
        "cli_report_jobs1": [exe, "report", str(run), "-o", str(out / "cli-1"), "--no-match-views", "--jobs", "1"],
    }
    times: dict[str, float | None] = {}
    for cmd in commands.values():  # untimed: writes the bytecode cache, warms the file cache
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, check=False)
    walls: dict[str, list[float]] = {name: [] for name in commands}
    cpus: dict[str, list[float]] = {name: [] for name in commands}
    failed: set[str] = set()
    # round-robin, so that a machine that speeds up or slows down does so for every command alike
    for _ in range(repeat):
        for name, cmd in commands.items():
            if name in failed:
                continue
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            start = time.perf_counter()
            done = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, check=False)
            walls[name].append(time.perf_counter() - start)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus[name].append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            if done.returncode != 0:  # an older tralign without this option
                failed.add(name)
    for name in commands:
        times[f"{name}_s"] = statistics.median(walls[name]) if name not in failed else None
        times[f"{name}_cpu_s"] = statistics.median(cpus[name]) if name not in failed else None
    for kind in ("_s", "_cpu_s"):
        base = times[f"cli_summary{kind}"]
        for name in ("cli_report", "cli_report_jobs1", "cli_report_tables"):
            if base and times.get(f"{name}{kind}") is not None:
                times[f"{name}_over_summary{kind.replace('_s', '')}"] = times[f"{name}{kind}"] / base  # type: ignore[operator]
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=1000, help="pairs per method")
    parser.add_argument("--methods", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()
    pin_threads(1)
    from tralign.reporting.report import build_report
    from tralign.reporting.summary import format_summary

    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        synthetic_run(run, args.pairs, args.methods)
        n_rows = len(load_results(run))
        n_groups = len(summarize(load_results(run), by="position"))
        try:
            build_report(run, Path(tmp) / "warm", match_views=False, jobs=1)  # warm-up: imports, font cache
            one_process = {"jobs": 1}
        except TypeError:  # an older tralign, which has no worker process
            build_report(run, Path(tmp) / "warm", match_views=False)
            one_process = {}
        out: dict[str, Any] = {"rows": n_rows, "groups_by_position": n_groups, "load_average_before": os.getloadavg()}
        out["summary_s"] = median_s(lambda: format_summary(summarize(load_results(run)), "table"), args.repeat)
        try:
            out["summary_ci_s"] = median_s(lambda: format_summary(summarize(load_results(run), ci=True), "table"), args.repeat)
            out["report_tables_s"] = median_s(
                lambda: build_report(run, Path(tmp) / "t", match_views=False, figures_too=False), args.repeat
            )
        except TypeError:  # an older tralign without intervals or --no-figures: time what it has
            out["summary_ci_s"] = out["report_tables_s"] = None
        out["report_s"] = median_s(lambda: build_report(run, Path(tmp) / "out", match_views=False, **one_process), args.repeat)
        out.update(cli_times(run, Path(tmp), args.repeat))
    out["load_average_after"] = os.getloadavg()
    timed = [k for k in ("summary_s", "summary_ci_s", "report_tables_s", "report_s") if out.get(k) is not None]
    for key, cpu in zip(timed, CPU_TIMES.values(), strict=False):
        out[key.replace("_s", "_cpu_s")] = cpu
    for kind in ("_s", "_cpu_s"):
        base = out[f"summary{kind}"]
        for name in ("report", "report_tables"):
            if out.get(f"{name}{kind}") is not None:
                out[f"{name}_over_summary{kind.replace('_s', '')}"] = out[f"{name}{kind}"] / base
    out["rows"] = rows_of(out)
    out["machine"] = machine_of(out)
    print(json.dumps(out, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


#: the rows of the docs' table (``bench-table`` marker): the commands as a user runs them
CLI_ROWS = (
    ("tralign summary RUN", "cli_summary"),
    ("tralign summary RUN --ci", "cli_summary_ci"),
    ("tralign report RUN --no-match-views --no-figures", "cli_report_tables"),
    ("tralign report RUN --no-match-views", "cli_report"),
    ("tralign report RUN --no-match-views --jobs 1", "cli_report_jobs1"),
)


def rows_of(out: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per command: medians of wall and CPU seconds, and each over ``summary``'s."""
    rows = []
    for command, key in CLI_ROWS:
        wall, cpu = out.get(f"{key}_s"), out.get(f"{key}_cpu_s")
        base_wall, base_cpu = out.get("cli_summary_s"), out.get("cli_summary_cpu_s")
        rows.append(
            {
                "command": f"`{command}`",
                "wall_s": None if wall is None else round(wall, 2),
                "cpu_s": None if cpu is None else round(cpu, 2),
                "wall_over_summary": None if wall is None or not base_wall else round(wall / base_wall, 2),
                "cpu_over_summary": None if cpu is None or not base_cpu else round(cpu / base_cpu, 2),
            }
        )
    return rows


def machine_of(out: dict[str, Any]) -> dict[str, Any]:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from common import machine

    described = machine()
    described["load_average"] = list(out["load_average_before"])
    described["load_average_after"] = list(out["load_average_after"])
    import tralign

    described["tralign"] = str(Path(tralign.__file__).resolve().parent)
    return described


if __name__ == "__main__":
    main()
