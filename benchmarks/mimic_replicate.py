"""The default ``fuse`` against ``fuse:mimic=none`` on glare rendered with another seed (issue 21, docs/glare.md).

``+mimic`` was screened and confirmed on the robustness grid's renditions (condition seed 0). Glare's
source position and the rest of its rendition are drawn per pair from the seed, so a second seed is
a second set of glared images of the same pairs: a check that the gain is not a property of one
rendition. Nothing is chosen here; both fusions run in one run folder per data set:

    tralign robustness run --threads 1 --jobs 2 -q --no-summary --condition glare --condition-seed 1 \\
        -o /work/runs/mimic/seed1 ../shared/data/stromovka -m fuse -m fuse:mimic=none
    tralign robustness run ... ../shared/data/michigan --protocol all-pairs (the same)
    python benchmarks/mimic_replicate.py michigan=/work/runs/mimic/seed1/michigan \\
        stromovka=/work/runs/mimic/seed1/stromovka --json docs/results/mimic-seed1.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_failures
from mimic_lodo import compare, delta

DEFAULT, WITHOUT = "fuse", "fuse:mimic=none"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", help="NAME=RUN_FOLDER")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine, named_folders

    started = machine()
    rows = []
    for name, folder in named_folders(args.sets).items():
        plain, default = run_failures(folder, WITHOUT), run_failures(folder, DEFAULT)
        grid_delta = delta(plain, default)["grid Δ fail % [95 % CI]"]
        for r in compare(plain, default):
            cell = "glare, all three" if r["cell"] == "grid" else r["cell"]
            row = {"dataset": name, "cell": cell, "renditions": r["renditions"], "fuse:mimic=none": r["plain"]}
            row |= {"fuse": r["mimic"], "fixed / broken": f"{r['fixed']} / {r['broken']}", "p": f"{r['p']:.2g}"}
            row["Δ fail % [95 % CI] (pairs resampled)"] = grid_delta if r["cell"] == "grid" else "–"
            rows.append(row)
            print(row)
    finish("mimic_replicate", {"rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
