"""``+flat`` (both images flat-fielded) chosen on one set, reported on the other (issue 21, docs/night.md).

The rule, written and committed before the grid runs of ``+flat`` (seen before: a pilot on Stromovka
alone, the three members flat-fielded at window 1/8, clean / night 0.3 / night 0.9 failures against the
plain members: STAR/BRIEF 19 -> 21 / 21 -> 24 / 42 -> 45, XFeat votes 10 -> 13 / 14 -> 13 / 27 -> 27,
Siamese curve 12 -> 12 / 20 -> 17 / 34 -> 28; and everything of the +mimic screens):

* members: ``fuse``'s three, plain (the robustness grid's run of the default ``fuse``,
  /work/runs/robustness-mimic) or with ``+flat`` (window 1/8, fixed a priori: ``+deglare``'s window;
  the illumination estimated on the image reduced by 8, changed after the first Stromovka grid run
  proved too slow at full size: that run was stopped unfinished, unread, and restarted from empty);
* on the tuning set T a member takes ``+flat`` if over T's 19 grid cells it fails on fewer renditions
  than the plain member with no more clean failures (``mimic_lodo.pick``); ``+flat`` has no parameter
  chosen on a set, so a member's rows on the other set are its report there;
* the fused candidate is today's default ``fuse`` (``mimic=0|1|1``, XFeat through ONNX Runtime) whose
  members carry ``&flat`` where **both** sets picked it (none: nothing is built). It replaces the
  default only if on both sets its clean failures are no more than ``fuse``'s, its grid failures
  fewer, no cell worse by more than one rendition, **and** on at least one set the 95 % interval of the
  grid's failure-rate difference, pairs resampled (``mimic_lodo.grid_interval``), lies below 0 (the
  +mimic screens' lesson: a rendition-level McNemar test overstates the evidence).

    B=/work/runs/robustness-mimic F=/work/runs/flat
    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o $F ../shared/data/stromovka \\
        -m grief-star-brief+flat -m grief-xfeat:scale=0.5+flat -m snn-xfeat+flat
    tralign robustness run ... ../shared/data/michigan --protocol all-pairs (the same)
    python benchmarks/flat_lodo.py michigan=$B/michigan,$F/michigan stromovka=$B/stromovka,$F/stromovka --fused-spec
    (run the printed candidate on both sets into $F, then)
    python benchmarks/flat_lodo.py michigan=$B/michigan,$F/michigan stromovka=$B/stromovka,$F/stromovka \\
        --json docs/results/flat-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_failures, run_folders
from mimic_lodo import MEMBERS, compare, delta, fused_candidate, pick, table_row


def fused_spec(picked: set[str]) -> str:
    members = "|".join(f"{m}&flat" if m in picked else m for m in MEMBERS)
    return f"fuse:members={members},mimic=0|1|1,xfeat_runtime=onnx"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=PLAIN_RUN,FLAT_RUN")
    parser.add_argument("--fused-spec", action="store_true", help="print the fused candidate, and stop")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    folders = run_folders(args.sets, runs=2)
    picks: dict[str, set[str]] = {}
    table = []
    for name, (plain_run, flat_run) in folders.items():
        picks[name] = set()
        for member in MEMBERS:
            plain, flat = run_failures(plain_run, member), run_failures(flat_run, f"{member}+flat")
            rows = compare(plain, flat)
            if pick(rows):
                picks[name].add(member)
            picked = "yes" if member in picks[name] else "no"
            table.append({"dataset": name, "method": f"{member}+flat", **table_row(rows), **delta(plain, flat), "picked": picked})
    both = set.intersection(*picks.values())
    spec = fused_spec(both) if both else None
    if args.fused_spec:
        print(spec or "")
        return
    result: dict[str, Any] = {"picks": {n: sorted(p) for n, p in picks.items()}, "fused": spec, "rows": table}
    if spec:
        result["confirmed"] = fused_candidate(folders, spec, table)
    for row in table:
        print(row)
    print("picks:", result["picks"], "fused:", spec, "confirmed:", result.get("confirmed"))
    finish("flat_lodo", result, args.json, started)


if __name__ == "__main__":
    main()
