"""The Siamese member at a coarser input height, chosen on one set, reported on the other (issue 21, docs/night.md).

Why: both sets' nights want more spatial integration (docs/night.md, "What the torch lights": noise in Michigan's
lit centre, few photons in Stromovka's dark periphery). ``snn-xfeat`` sees images at 192 px high (one feature
column per 16 px of a 384-px image); ``snn-xfeat:input_height=H`` feeds XFeat a smaller image, so each feature
sums more pixels and the centre window covers the same part of the image. Nothing was run at another height
before this rule was written (docs/night.md listed "a scale for snn-xfeat" as not tried).

The rule, committed before the runs:

* candidates: ``H`` in (96, 128), fixed a priori (half and two thirds of 192); the member alone is run over
  the robustness grid of each set (19 cells, condition seed 0) and compared with the plain ``snn-xfeat`` of
  the default ``fuse``'s grid run (/work/runs/robustness-mimic);
* on the tuning set T, ``H`` is picked if over T's grid it fails on fewer renditions than the plain member
  with no more clean failures (``mimic_lodo.pick``); of two picked heights the one with fewer grid failures
  (a tie: the larger, nearer the default); a set's rows are its report for the other set's pick;
* the fused candidate is today's default ``fuse`` (``mimic=0|1|1``, XFeat through ONNX Runtime) with the
  Siamese member at ``H``, only where **both** sets picked the same ``H`` (else nothing is built); it replaces
  the default only if ``mimic_lodo.confirmed_by_interval`` holds (on both sets clean no worse, grid fewer, no
  cell worse by more than one rendition; on at least one set the grid interval, pairs resampled, below 0).

    B=/work/runs/robustness-mimic H=/work/runs/snn-height
    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o $H ../shared/data/stromovka \\
        -m snn-xfeat:input_height=96 -m snn-xfeat:input_height=128
    tralign robustness run ... ../shared/data/michigan --protocol all-pairs (the same)
    python benchmarks/snn_height_lodo.py michigan=$B/michigan,$H/michigan stromovka=$B/stromovka,$H/stromovka --fused-spec
    (run the printed candidate on both sets into $H, then)
    python benchmarks/snn_height_lodo.py michigan=$B/michigan,$H/michigan stromovka=$B/stromovka,$H/stromovka \\
        --json docs/results/snn-height-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_failures, run_folders
from mimic_lodo import compare, delta, fused_candidate, pick, table_row

HEIGHTS = (96, 128)
SIAMESE = "snn-xfeat"


def member(height: int) -> str:
    return f"{SIAMESE}:input_height={height}"


def fused_spec(height: int) -> str:
    return f"fuse:members=grief-star-brief|grief-xfeat:scale=0.5|{SIAMESE}:input_height={height},mimic=0|1|1,xfeat_runtime=onnx"


def grid_failures(rows: list[dict[str, Any]]) -> int:
    return int(next(r for r in rows if r["cell"] == "grid")["mimic"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=PLAIN_RUN,HEIGHT_RUN")
    parser.add_argument("--fused-spec", action="store_true", help="print the fused candidate, and stop")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    folders = run_folders(args.sets, runs=2)
    picks: dict[str, int | None] = {}
    table = []
    for name, (plain_run, height_run) in folders.items():
        plain = run_failures(plain_run, SIAMESE)
        picked = []
        for height in HEIGHTS:
            rows = compare(plain, run_failures(height_run, member(height)))
            if pick(rows):
                picked.append((grid_failures(rows), -height, height))
            table.append(
                {
                    "dataset": name,
                    "method": member(height),
                    **table_row(rows),
                    **delta(plain, run_failures(height_run, member(height))),
                }
            )
        picks[name] = min(picked)[2] if picked else None
        for row in table:
            if row["dataset"] == name:
                row["picked"] = "yes" if row["method"] == (member(picks[name]) if picks[name] else None) else "no"
    agreed = set(picks.values())
    spec = fused_spec(agreed.pop()) if len(agreed) == 1 and None not in agreed else None
    if args.fused_spec:
        print(spec or "")
        return
    result: dict[str, Any] = {"picks": picks, "fused": spec, "rows": table}
    if spec:
        result["confirmed"] = fused_candidate(folders, spec, table)
    for row in table:
        print(row)
    print("picks:", picks, "fused:", spec, "confirmed:", result.get("confirmed"))
    finish("snn_height_lodo", result, args.json, started)


if __name__ == "__main__":
    main()
