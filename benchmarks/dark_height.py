"""The Siamese member at a coarser input height where the live image is under-exposed (issue 21, docs/night.md).

Why: ``snn-xfeat:input_height=96`` (each XFeat feature sums 4x the pixels of the default 192 px) lost over the
whole grid on both sets, mostly under glare, but alone it gained at night on Michigan (night 0.9: 46 -> 30
failures) and was flat on Stromovka (34 -> 33; docs/night.md, "The Siamese member at a coarser input height").
A switch needs a test, from the live image alone, that carries between the sets; the dark *share* did not
(Stromovka's backlit clean views are as "dark" as its nights), while the *mean grey level* separated clean from
night 0.9 on both (clean >= 44 / 91, night 0.9 <= 24 / 24, Michigan / Stromovka): it is the exposure the
camera reached, which the renderer's night lowers with severity. Noise estimates were looked at first and do not
separate night (the night renderer's 8-bit output is dark, so its noise is below one grey level; transition has
more): not used. This hypothesis was formed after seeing both sets' *member* rows at 96 px, never a fused row
with the member at 96 px.

The rule, committed before any run of ``fuse`` with the member at 96 px:

* gate: the live image (grey, as ``fuse`` loads it) has a mean grey level below ``theta``; on the tuning set T,
  ``theta`` is the midpoint between the largest mean of T's night-0.9 live images and the smallest mean of T's
  clean images (map and live), as ``+darkscale``'s dark-share threshold was set;
* candidate, reported on set R with T's ``theta``: per rendition, the estimate of today's default ``fuse`` with
  the Siamese member at ``input_height=96`` (``CANDIDATE``) where the gate opens, today's ``fuse`` (its rows of the
  robustness grid run) elsewhere; every cell of R's robustness grid (19 cells, condition seed 0);
* it becomes the default only if ``mimic_lodo.confirmed_by_interval`` holds over the two directions (on both
  sets clean no worse, grid fewer, no cell worse by more than one rendition; on at least one set the grid
  interval, pairs resampled, below 0); the shipped ``theta`` would then be the smaller of the two (the gate that
  opens on fewer images). Otherwise nothing is built and the result is reported.

    python benchmarks/dark_height.py gates ../shared/data/stromovka --json /work/runs/dark/gates-stromovka.json
    python benchmarks/dark_height.py gates ../shared/data/michigan --protocol all-pairs \\
        --json /work/runs/dark/gates-michigan.json
    python benchmarks/dark_height.py cells   # the conditions to run CANDIDATE on, per set (where a gate opens)
    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/dark ../shared/data/stromovka \\
        -m "$CANDIDATE" --condition ...      # (and Michigan, --protocol all-pairs)
    python benchmarks/dark_height.py screen michigan=/work/runs/robustness-mimic/michigan,/work/runs/dark/michigan \\
        stromovka=/work/runs/robustness-mimic/stromovka,/work/runs/dark/stromovka --json docs/results/dark-height.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

CANDIDATE = "fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat:input_height=96,mimic=0|1|1"
GATES = Path("/work/runs/dark")
SETS = ("michigan", "stromovka")


def grey_mean(img: Any) -> float:
    from tralign.images import to_gray

    return float((img if img.ndim == 2 else to_gray(img)).mean())


def gates(args: argparse.Namespace) -> None:
    """Every rendition's live mean grey (run-folder pair ids) and the set's own ``theta``."""
    from glare_weights import views

    means: dict[str, float] = {}
    clean_min, night_max = float("inf"), float("-inf")
    for cell, ds in views(args.dataset, args.protocol):
        for p in ds.pairs:
            means[p.id] = grey_mean(p.live_image.load(color=False))
            if cell == "clean":
                clean_min = min(clean_min, means[p.id], grey_mean(p.map_image.load(color=False)))
            elif cell == "night-0.9":
                night_max = max(night_max, means[p.id])
        print(f"{cell:>18} done", flush=True)
    theta = (clean_min + night_max) / 2
    record = {"theta": theta, "clean_min": clean_min, "night_0.9_max": night_max, "means": means}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(record) + "\n")
    print(f"theta {theta:.2f} (clean min {clean_min:.2f}, night 0.9 max {night_max:.2f})")


def load_gates(name: str) -> dict[str, Any]:
    return json.loads((GATES / f"gates-{name}.json").read_text())


def opened(reported: str, tuning: str) -> dict[str, bool]:
    theta = load_gates(tuning)["theta"]
    return {pid: m < theta for pid, m in load_gates(reported)["means"].items()}


def cells(args: argparse.Namespace) -> None:
    from common import run_cell

    for reported, tuning in (("michigan", "stromovka"), ("stromovka", "michigan")):
        count: dict[str, int] = {}
        for pid, is_open in opened(reported, tuning).items():
            count[run_cell(pid)] = count.get(run_cell(pid), 0) + int(is_open)
        print(reported, f"theta of {tuning} = {load_gates(tuning)['theta']:.2f}", {c: n for c, n in count.items() if n})


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine, run_failures, run_folders
    from mimic_lodo import compare, confirmed_by_interval, delta, grid_interval, table_row

    started = machine()
    table, rows_by_set, intervals = [], {}, {}
    for reported, (grid_run, candidate_run) in run_folders(args.sets, runs=2).items():
        tuning = next(n for n in SETS if n != reported)
        gate = opened(reported, tuning)
        today = run_failures(grid_run, "fuse")
        fused = run_failures(candidate_run, CANDIDATE)
        missing = [i for i in today if gate[i] and i not in fused]
        if missing:
            raise SystemExit(f"{reported}: {len(missing)} gated renditions have no row of {CANDIDATE}, e.g. {missing[0]}")
        candidate = {i: fused[i] if gate[i] else today[i] for i in today}
        rows_by_set[reported], intervals[reported] = compare(today, candidate), grid_interval(today, candidate)
        gated = sum(gate[i] for i in today)
        table.append(
            {
                "reported on": reported,
                "theta (from)": f"{load_gates(tuning)['theta']:.1f} ({tuning})",
                "gated renditions": f"{gated} of {len(today)}",
                **table_row(rows_by_set[reported]),
                **delta(today, candidate),
            }
        )
    verdict = confirmed_by_interval(rows_by_set, intervals)
    for row in table:
        print(row)
    print("confirmed" if verdict else "not confirmed")
    cells_out = [{"dataset": name, **row} for name, rows in rows_by_set.items() for row in rows]
    finish("dark-height", {"candidate": CANDIDATE, "rows": table, "cells": cells_out, "confirmed": verdict}, args.json, started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("gates")
    g.add_argument("dataset")
    g.add_argument("--protocol")
    g.add_argument("--json", required=True)
    sub.add_parser("cells")
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs=2, help="NAME=GRID_RUN,CANDIDATE_RUN")
    s.add_argument("--json")
    args = parser.parse_args()
    {"gates": gates, "cells": cells, "screen": screen}[args.cmd](args)


if __name__ == "__main__":
    main()
