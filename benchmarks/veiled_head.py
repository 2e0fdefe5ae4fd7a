"""The condition-augmented Siamese head inside ``fuse`` only where the live image is veiled (issue 21).

The collected table of docs/night.md ("Every technique measured inside fuse") shows one large
out-of-sample gain: ``fuse`` with the Siamese member swapped for the head trained on Michigan
with synthetic-condition augmentation (``snn-xfeat-michigan-aug``) fails on 34 instead of 49 of
Stromovka's glare-0.9 pairs (21 fixed / 6 broken, p = 0.003; the Stromovka-trained head on
Michigan: 42 -> 39, p = 0.29) — and loses clean, transition and JPEG pairs. ``+deglare``'s floor
gate (docs/glare.md) tells a veiled image (no black left: glare, fog) from a clean or night one
without looking at the pair's truth, and it shuts on every clean and night image of both sets. So:
the augmented head where the live image is veiled, today's ``fuse`` elsewhere.

This hypothesis was formed after seeing those glare-0.9 and fog/transition/JPEG-0.9 rows of both
directions, so severity 0.9 cannot test it. The rule, written and committed before any run of this
script's evaluations (severities 0.3 and 0.6 of the augmented-head ``fuse`` have never been run):

* candidate, reported on set R with the head trained on the other set T: per pair, the estimate of
  ``fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat-T-aug`` when the pair's live image
  (grey, as ``fuse`` loads it) passes ``+deglare``'s floor gate at T's floor (Michigan 0.005,
  Stromovka 0.004: docs/glare.md's rule), else today's ``fuse`` (its rows of the robustness grid run);
* every grid cell of R where the gate opens on some live image (clean, glare, fog and transition at
  0.3 / 0.6 / 0.9 are evaluated; night, motion blur and JPEG too if the gate opens there), against
  today's ``fuse`` on the same pairs: failures, fixed / broken, one-sided exact McNemar p;
* **confirmed** only if at glare 0.6 the candidate fails no more often than ``fuse`` on both sets and
  has p < 0.05 on at least one, and in no cell of either set does it fail on more than one pair
  more than ``fuse``; then the robustness ratio of the whole grid is recomputed with it (cells where
  the gate never opens are today's by construction) and it becomes a default candidate;
* glare 0.9 is reported too, labelled as the cell the hypothesis came from.

    python benchmarks/veiled_head.py gates ../shared/data/stromovka --floor 0.005 --json /work/runs/veiled/gates-stromovka.json
    python benchmarks/veiled_head.py gates ../shared/data/michigan --protocol all-pairs --floor 0.004 \
        --json /work/runs/veiled/gates-michigan.json
    tralign robustness run ../shared/data/stromovka \
        -m 'fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat-michigan-aug' \
        --condition clean --condition glare --condition fog --condition transition -o /work/runs/veiled --no-summary
    tralign robustness run ../shared/data/michigan --protocol all-pairs \
        -m 'fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat-stromovka-aug' \
        --condition clean --condition glare --condition fog --condition transition -o /work/runs/veiled --no-summary
    python benchmarks/veiled_head.py screen --json docs/results/veiled-head.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


sys.path.insert(0, str(Path(__file__).resolve().parent))

GRID = Path("/work/runs/robustness-now")  # today's fuse on every cell of both sets (docs/robustness.md)
RUNS = Path("/work/runs/veiled")
HEADS = {"stromovka": "snn-xfeat-michigan-aug", "michigan": "snn-xfeat-stromovka-aug"}
FLOORS = {"stromovka": 0.005, "michigan": 0.004}  # the floor rule of the set the head was trained on
CONDITIONS = ("glare", "fog", "transition", "night", "motion-blur", "jpeg")
SEVERITIES = (0.3, 0.6, 0.9)
THRESHOLD = 35.0


def spec_for(reported: str) -> str:
    return f"fuse:members=grief-star-brief|grief-xfeat:scale=0.5|{HEADS[reported]}"


def gates(args: argparse.Namespace) -> None:
    """pair id -> whether the live image passes the floor gate (no clipped test), every cell."""
    from glare_weights import write_gates

    write_gates(args.dataset, args.protocol, args.floor, 0.0, args.json)


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine, run_cell, run_failures
    from multiscale_fuse import paired

    started = machine()
    rows = []
    for reported in ("stromovka", "michigan"):
        gate = json.loads((RUNS / f"gates-{reported}.json").read_text())["gates"]
        today = run_failures(GRID / reported, "fuse", THRESHOLD)
        aug = run_failures(RUNS / reported, spec_for(reported), THRESHOLD)
        cells: dict[str, list[str]] = {}
        for pid in today:
            cells.setdefault(run_cell(pid), []).append(pid)
        grid_order = ["clean"] + [c if s == 0.6 else f"{c}-s{s}" for c in CONDITIONS for s in SEVERITIES]
        for cell in sorted(cells, key=grid_order.index):
            ids = cells[cell]
            opened = [i for i in ids if gate.get(i, False)]
            if not opened:
                continue
            missing = [i for i in opened if i not in aug]
            if missing:
                raise SystemExit(f"{reported} {cell}: {len(missing)} gated pairs have no row of {spec_for(reported)}")
            cand = {i: aug[i] if gate[i] else today[i] for i in ids}
            base, other, fixed, broken, p = paired({i: today[i] for i in ids}, cand)
            rows.append(
                {
                    "reported_on": reported,
                    "head": HEADS[reported],
                    "cell": cell,
                    "n": len(ids),
                    "gated": len(opened),
                    "fuse_failures": int(sum(base)),
                    "candidate_failures": int(sum(other)),
                    "fixed": fixed,
                    "broken": broken,
                    "p_better": p,
                    "note": "hypothesis formed here" if cell.startswith("glare") and cell.endswith("0.9") else "",
                }
            )
    for row in rows:
        print(row)
    finish("veiled-head", {"rows": rows}, args.json, started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    from glare_weights import add_gates_parser

    add_gates_parser(sub)
    s = sub.add_parser("screen")
    s.add_argument("--json")
    args = parser.parse_args()
    {"gates": gates, "screen": screen}[args.cmd](args)


if __name__ == "__main__":
    main()
