"""Whether any method has the night answer: the pairs no method of a set is right on, clean and at night 0.9 (issue 21).

``night_headroom`` / ``grid_headroom`` count the pairs on which none of ``fuse``'s three members is within 35 px of the
truth. This adds two methods that are not members: the Siamese member with ``template=both`` (docs/night.md, "The live
image's window as well as the map's") and ``ncc`` (the map's centre strip slid over the live image), from their grid
runs, and counts the pairs beyond every method of each set of methods. The truth only counts; nothing is chosen here.

    R=/work/runs; python benchmarks/night_evidence.py \\
        michigan=$R/robustness-mimic/michigan,$R/template/michigan,$R/ncc/michigan \\
        stromovka=$R/robustness-mimic/stromovka,$R/template/stromovka,$R/ncc/stromovka --json docs/results/night-evidence.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import finish, machine, run_cell, run_failures, run_folders

MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat")
BOTH, NCC = "snn-xfeat:template=both", "ncc"
SETS = {
    "the three members": MEMBERS,
    "members + template=both": (*MEMBERS, BOTH),
    "members + ncc": (*MEMBERS, NCC),
    "members + template=both + ncc": (*MEMBERS, BOTH, NCC),
}
CELLS = ("clean", "night-s0.9")


def rows_for(name: str, default_run: str, template_run: str, ncc_run: str) -> list[dict[str, Any]]:
    failed = {m: run_failures(default_run, m) for m in ("fuse", *MEMBERS)}
    failed[BOTH], failed[NCC] = run_failures(template_run, BOTH), run_failures(ncc_run, NCC)
    out = []
    for cell in CELLS:
        ids = [i for i in failed["fuse"] if run_cell(i) == cell]
        row: dict[str, Any] = {
            "dataset": name,
            "cell": cell,
            "pairs": len(ids),
            "fuse failures": sum(failed["fuse"][i] for i in ids),
        }
        row.update({f"{m} failures": sum(failed[m][i] for i in ids) for m in (BOTH, NCC)})
        for label, methods in SETS.items():
            row[f"no method right: {label}"] = sum(all(failed[m][i] for m in methods) for i in ids)
        out.append(row)
    clean = out[0]["fuse failures"]
    out[1]["goal: at most"] = 2 * clean
    out[0]["goal: at most"] = "–"
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", help="NAME=DEFAULT_RUN,TEMPLATE_RUN,NCC_RUN (robustness run folders of one set)")
    parser.add_argument("--json")
    args = parser.parse_args()
    started = machine()
    table = []
    for name, runs in run_folders(args.sets, runs=3).items():
        table += rows_for(name, *runs)
    for row in table:
        print(row)
    finish("night_evidence", {"rows": table}, args.json, started)


if __name__ == "__main__":
    main()
