"""How far a better rule among ``fuse``'s members could go over the whole robustness grid (issue 21).

For each data set, from one robustness run folder holding ``fuse`` and its three members on every
pair of every cell (docs/robustness.md): per cell, ``fuse``'s failures, each member's, and the
*oracle* count — the pairs on which no member is within 35 px of the truth (no rule that picks one
member's answer can get them right); then the grid's totals against what the issue's ratio goal
(at most 1.5, with the clean rate no worse than today's) allows: 1.5 x today's clean failures per
cell, summed over the 18 cells. The truth is used only to count, after the fact; nothing here
chooses a parameter.

    python benchmarks/grid_headroom.py michigan=/work/runs/robustness-full/michigan \\
        stromovka=/work/runs/robustness-full/stromovka --json docs/results/grid-headroom.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import finish, machine, named_folders, run_cell, run_failures

MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat")
CONDITIONS = ("night", "transition", "fog", "motion-blur", "glare", "jpeg")
# a robustness run names a cell <condition>-s<severity>, the default severity 0.6 without it
GRID_ORDER = ["clean"] + [c if s == 0.6 else f"{c}-s{s}" for c in CONDITIONS for s in (0.3, 0.6, 0.9)]
GOAL_RATIO = 1.5


def rows_for(name: str, run: Path) -> list[dict]:
    failed = {m: run_failures(run, m) for m in ("fuse", *MEMBERS)}
    cells: dict[str, list[str]] = {}
    for pid in failed["fuse"]:
        cells.setdefault(run_cell(pid), []).append(pid)
    out = []
    for cell in sorted(cells, key=GRID_ORDER.index):
        ids = cells[cell]
        row = {"dataset": name, "cell": cell, "pairs": len(ids), "fuse failures": sum(failed["fuse"][i] for i in ids)}
        for m in MEMBERS:
            row[f"{m} failures"] = sum(failed[m][i] for i in ids)
        row["no member right"] = sum(all(failed[m][i] for m in MEMBERS) for i in ids)
        out.append(row)
    grid = [r for r in out if r["cell"] != "clean"]
    clean = next(r for r in out if r["cell"] == "clean")
    out.append(
        {
            "dataset": name,
            "cell": f"grid ({len(grid)} cells)",
            "pairs": sum(r["pairs"] for r in grid),
            "fuse failures": sum(r["fuse failures"] for r in grid),
            **{f"{m} failures": sum(r[f"{m} failures"] for r in grid) for m in MEMBERS},
            "no member right": sum(r["no member right"] for r in grid),
            "goal: at most": round(GOAL_RATIO * clean["fuse failures"] * len(grid), 1),
        }
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="NAME=robustness run folder with fuse and its members")
    parser.add_argument("--json")
    args = parser.parse_args()
    started = machine()
    rows = []
    for name, folder in named_folders(args.runs).items():
        rows += rows_for(name, folder)
    for row in rows:
        print(row)
    finish("grid-headroom", {"rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
