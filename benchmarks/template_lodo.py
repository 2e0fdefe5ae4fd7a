"""The Siamese member's correlation with the live image's window as well as the map's (issue 21).

``snn-xfeat`` slides the map's centre window (384 px of 1024) over the live image (the thesis's
layout). At night the torch lights the live image's centre and leaves its edges to shot noise, so at
a large shift half of every comparison is the live's dark edge: the correlation is diluted exactly
where the answer is far from zero. With ``template=live`` the live's centre window, its lit part, is
slid over the whole map instead (the map is well exposed everywhere); ``template=both`` averages the
two curves on their common shifts, so by day nothing of the default's evidence is dropped. Neither has
a parameter: the option is a choice among three, made per set below.

**Pilot** (seen before this rule; ``benchmarks/template_pilot.py``, the member alone, failures of 330 /
101 pairs): Michigan clean 27 / 22 / 25 (map / live / both), night 0.9 46 / 48 / 41; Stromovka clean
12 / 18 / 9, night 0.9 34 / 27 / 24. By each set's clean + night 0.9 sum (the choice, made on each
set for the other): Michigan 73 / 70 / 66 and Stromovka 46 / 45 / 33 both pick ``both``. Nothing of
the fusion or of the robustness grid beyond those two cells was run with the option before this rule.

**The rule** (committed before any grid run of the option):

* the candidate on both sets is today's default with ``snn-xfeat:template=both`` as its third
  member (``fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat:template=both,
  mimic=0|1|1,xfeat_runtime=onnx``), run over the robustness grid (clean and the six conditions at
  0.3, 0.6, 0.9, condition seed 0) against the default ``fuse`` of /work/runs/robustness-mimic;
* it **replaces the default** by the rule of the earlier screens (``mimic_lodo.no_loss`` on both sets:
  clean failures no more than ``fuse``'s, grid failures fewer, no cell worse by more than one
  rendition; and on at least one set the pair-clustered bootstrap interval of the grid's failure-rate
  difference, ``mimic_lodo.grid_interval``, below zero);
* ``snn-xfeat``'s own default becomes ``template=both`` by the same rule applied to the member alone
  against ``snn-xfeat`` (both run over the same grid);
* reported either way: per cell failures, renditions fixed / broken, one-sided exact McNemar p, the
  grid interval, for the fused candidate and the member.

    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/template ../shared/data/stromovka \\
        -m "$(python benchmarks/template_lodo.py --spec)" -m snn-xfeat:template=both
    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/template ../shared/data/michigan \\
        --protocol all-pairs -m "$(python benchmarks/template_lodo.py --spec)" -m snn-xfeat:template=both
    python benchmarks/template_lodo.py michigan=/work/runs/robustness-mimic/michigan,/work/runs/template/michigan \\
        stromovka=/work/runs/robustness-mimic/stromovka,/work/runs/template/stromovka --json docs/results/template-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_failures, run_folders
from mimic_lodo import compare, confirmed_by_interval, grid_interval, interval_cell, no_loss, table_row

MEMBER = "snn-xfeat:template=both"
CANDIDATE = f"fuse:members=grief-star-brief|grief-xfeat:scale=0.5|{MEMBER},mimic=0|1|1,xfeat_runtime=onnx"
ROLES = (("fused, against fuse", "fuse", CANDIDATE), ("member, against snn-xfeat", "snn-xfeat", MEMBER))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="*", help="NAME=DEFAULT_RUN,CANDIDATE_RUN (robustness run folders of one data set)")
    parser.add_argument("--spec", action="store_true", help="print the fused candidate's spec, and stop")
    parser.add_argument("--json")
    args = parser.parse_args()
    if args.spec:
        print(CANDIDATE)
        return
    from common import finish, machine

    started = machine()
    folders = run_folders(args.sets, runs=2)
    table, cells = [], []
    by_role: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {role: ({}, {}) for role, _, _ in ROLES}
    for name, (default_run, candidate_run) in folders.items():
        for role, baseline, spec in ROLES:
            plain, other = run_failures(default_run, baseline), run_failures(candidate_run, spec)
            rows, interval = compare(plain, other), grid_interval(plain, other)
            cells += [{"dataset": name, "role": role, **r} for r in rows]
            by_role[role][0][name], by_role[role][1][name] = rows, interval
            shown = spec.replace("|", " / ")  # a table cell cannot hold "|"
            table.append({"dataset": name, "role": role, "method": shown, **table_row(rows), **interval_cell(interval)})
    verdicts = {}
    for role, (rows_by_set, intervals) in by_role.items():
        verdicts[role] = {
            "no_loss": {name: no_loss(rows) for name, rows in rows_by_set.items()},
            "interval_below_0": {name: hi < 0 for name, (_, _, hi) in intervals.items()},
            "replace the default": len(rows_by_set) == 2 and confirmed_by_interval(rows_by_set, intervals),
        }
    for row in table:
        print(row)
    for role, verdict in verdicts.items():
        print(role, verdict)
    finish("template_lodo", {"rows": table, "cells": cells, "verdicts": verdicts}, args.json, started)


if __name__ == "__main__":
    main()
