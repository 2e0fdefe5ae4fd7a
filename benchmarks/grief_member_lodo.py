"""``fuse`` with STAR/GRIEF instead of STAR/BRIEF, the comparisons evolved on the other set (issues 21 and 22).

``grief-star-grief`` (BRIEF's 256 comparisons evolved by GRIEF's algorithm, docs/grief.md) failed on
10.9 % of Stromovka's pairs against ``grief-star-brief``'s 18.8 % with the comparisons evolved on
Michigan, and at night 0.6 on 17.8 % against 30.7 %; on Michigan, evolved on Stromovka, 4.5 % against
3.3 % by day and 7.3 % against 8.5 % at night. It was never measured inside ``fuse``
(docs/fusion-confidence.md, "Not done"). Nothing is tuned here: the comparisons of each report are
those evolved on the other set, and the rest of the fusion is today's default.

**The rule** (written and committed before any run of the candidate; seen before it: the member's
numbers above, and every default ``fuse`` and member result of the robustness grid):

* the candidate on Stromovka is
  ``fuse:members=grief-star-grief:comparisons=grief-michigan|grief-xfeat:scale=0.5|snn-xfeat,mimic=0|1|1,
  xfeat_runtime=onnx`` (today's default with the first member replaced; the explicit ``mimic`` and
  runtime make the other two members exactly the default's), on Michigan the same with
  ``comparisons=grief-stromovka``; both run over the robustness grid (clean and the six conditions at
  0.3, 0.6, 0.9, condition seed 0), against the default ``fuse`` of /work/runs/robustness-mimic;
* it **replaces the default** only if on both sets it passes ``mimic_lodo.no_loss`` (clean failures
  no more than ``fuse``'s, grid failures fewer, no cell worse by more than one rendition) and on at
  least one set the pair-clustered bootstrap interval of the grid's failure-rate difference
  (``mimic_lodo.grid_interval``) lies below zero. The default's comparisons would then be
  ``grief-michigan`` (as ``grief-star-grief``'s and ``snn``'s defaults are trained on Michigan), and
  Michigan's rows would be reported with the Stromovka-evolved stand-in, as they are here;
* reported either way: per cell failures, renditions fixed / broken, one-sided exact McNemar p,
  the grid interval, and the member alone against ``grief-star-brief`` in the same cells; and the
  issue-22 consequence (Stromovka clean, the sequence track's single-pair floor).

    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/griefm ../shared/data/stromovka \\
        -m "$(python benchmarks/grief_member_lodo.py --spec stromovka)" -m grief-star-grief
    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/griefm ../shared/data/michigan \\
        --protocol all-pairs -m "$(python benchmarks/grief_member_lodo.py --spec michigan)" \\
        -m grief-star-grief:comparisons=grief-stromovka
    python benchmarks/grief_member_lodo.py michigan=/work/runs/robustness-mimic/michigan,/work/runs/griefm/michigan \\
        stromovka=/work/runs/robustness-mimic/stromovka,/work/runs/griefm/stromovka --json docs/results/grief-member-lodo.json

Outcome of screen 1 (docs/night.md): Michigan passes, Stromovka fails ``no_loss`` by one cell (glare
0.3: 11 -> 13 failures); not adopted.

**Screen 2: comparisons evolved under synthetic conditions** (this rule committed before the
evolutions ran; seen before it: screen 1's results). The issue asks for learned parts trained with
synthetic-condition augmentation of the training set only; GRIEF's evolution is one. ``tralign
evolve --condition-augment all`` adds, beside every training pair, two pairs whose live image is
rendered under a random condition at a severity drawn in 0.3-1.0 (the settings the augmented
Siamese head used, fixed before it; docs/night.md), everything else as the shipped comparisons
(100 generations, seed 0, 600 keypoints): ``grief-michigan-aug`` (Michigan only) and
``grief-stromovka-aug`` (Stromovka only), shipped either way. Then screen 1 exactly, with
``--suffix=-aug`` (the comparisons ``grief-<other set>-aug``), against the same default ``fuse``
and the same rule; the member rows compare with ``grief-star-brief`` as before.

    tralign evolve --dataset ../shared/data/michigan --out src/tralign/models/grief-michigan-aug --generations 100 \\
        --seed 0 --condition-augment all
    tralign evolve --dataset ../shared/data/stromovka --out src/tralign/models/grief-stromovka-aug --generations 100 \\
        --seed 0 --condition-augment all
    # the two robustness runs above with --suffix=-aug in the spec and the member, into /work/runs/griefa
    python benchmarks/grief_member_lodo.py --suffix=-aug \\
        michigan=/work/runs/robustness-mimic/michigan,/work/runs/griefa/michigan \\
        stromovka=/work/runs/robustness-mimic/stromovka,/work/runs/griefa/stromovka --json docs/results/grief-aug-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_failures, run_folders
from mimic_lodo import compare, confirmed_by_interval, grid_interval, interval_cell, no_loss, table_row

#: the comparisons each set is reported with: those evolved on the other set
COMPARISONS = {"michigan": "grief-stromovka", "stromovka": "grief-michigan"}


def member(dataset: str, suffix: str = "") -> str:
    comparisons = COMPARISONS[dataset] + suffix
    return "grief-star-grief" if comparisons == "grief-michigan" else f"grief-star-grief:comparisons={comparisons}"


def candidate(dataset: str, suffix: str = "") -> str:
    return (
        f"fuse:members=grief-star-grief:comparisons={COMPARISONS[dataset]}{suffix}|grief-xfeat:scale=0.5|snn-xfeat,"
        "mimic=0|1|1,xfeat_runtime=onnx"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="*", help="NAME=DEFAULT_RUN,CANDIDATE_RUN (robustness run folders of one data set)")
    parser.add_argument("--spec", choices=sorted(COMPARISONS), help="print the candidate's spec for a data set, and stop")
    parser.add_argument("--suffix", default="", help="of the comparisons' names (screen 2: -aug)")
    parser.add_argument("--json")
    args = parser.parse_args()
    if args.spec:
        print(candidate(args.spec, args.suffix))
        return
    from common import finish, machine

    started = machine()
    folders = run_folders(args.sets, runs=2)
    table, cells, fused_rows, intervals = [], [], {}, {}
    for name, (default_run, candidate_run) in folders.items():
        for role, baseline, spec in (
            ("fused, against fuse", "fuse", candidate(name, args.suffix)),
            ("member, against grief-star-brief", "grief-star-brief", member(name, args.suffix)),
        ):
            plain, other = run_failures(default_run, baseline), run_failures(candidate_run, spec)
            rows, interval = compare(plain, other), grid_interval(plain, other)
            cells += [{"dataset": name, "role": role, **r} for r in rows]
            if role.startswith("fused"):
                fused_rows[name], intervals[name] = rows, interval
            shown = spec.replace("|", " / ")  # a table cell cannot hold "|"
            table.append({"dataset": name, "role": role, "method": shown, **table_row(rows), **interval_cell(interval)})
    passes = {name: no_loss(rows) for name, rows in fused_rows.items()}
    below = {name: hi < 0 for name, (_, _, hi) in intervals.items()}
    confirmed = len(fused_rows) == 2 and confirmed_by_interval(fused_rows, intervals)
    result: dict[str, Any] = {"rows": table, "cells": cells, "no_loss": passes, "interval_below_0": below, "confirmed": confirmed}
    for row in table:
        print(row)
    print("no_loss:", passes, "interval below 0:", below, "replace the default:", confirmed)
    finish("grief_member_lodo", result, args.json, started)


if __name__ == "__main__":
    main()
