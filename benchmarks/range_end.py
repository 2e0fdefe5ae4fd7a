"""The Siamese curve's maximum at an end of its range: "no estimate", and what that does to ``fuse`` (docs/night.md).

A pair shifted past ``snn-xfeat``'s +-320 px got the end sample as its answer (350 px -> 320.0 at similarity
0.53). The rule, committed in f2beee6 before the grids below were re-run: such a maximum is "no estimate", and
the change lands for ``fuse`` unless ``fuse``'s failures over the grid, clean or at night 0.9 rise on either set
(otherwise it is reverted for ``fuse`` and reported). Three run folders per set, the robustness grid of the
default ``fuse`` and its members (19 cells, condition seed 0):

* BEFORE: the grid as committed (/work/runs/robustness-mimic), the end sample answered;
* DROPPED: ``fuse`` and ``snn-xfeat`` re-run with the rule, the curve left out of ``fuse`` where it has no answer;
* KEPT: ``fuse`` re-run again with the shipped form (``Estimate.evidence_only``: the curve still sums in ``fuse``).

    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o DROPPED ../shared/data/stromovka \\
        -m fuse -m grief-star-brief -m grief-xfeat:scale=0.5 -m snn-xfeat   # (and Michigan, --protocol all-pairs)
    python benchmarks/range_end.py michigan=BEFORE/michigan,DROPPED/michigan,KEPT/michigan \\
        stromovka=BEFORE/stromovka,DROPPED/stromovka,KEPT/stromovka --json docs/results/range-end.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_failures, run_folders
from mimic_lodo import compare, delta, table_row

SIAMESE = "snn-xfeat"
END_PX = 320.0


def end_answers(run: str) -> tuple[int, int]:
    """How often ``snn-xfeat`` answered an end of its curve in ``run``, and how often that was within 35 px."""
    import numpy as np

    from tralign.evaluation.store import load_results

    frame = load_results(run)
    frame = frame[frame["method"] == SIAMESE]
    at_end = np.isclose(np.abs(frame["estimate"].to_numpy(float)), END_PX)
    right = at_end & (np.abs(frame["estimate"].to_numpy(float) - frame["gt"].to_numpy(float)) <= 35.0)
    return int(at_end.sum()), int(right.sum())


def cell(rows: list[dict[str, Any]], name: str) -> dict[str, Any]:
    return next(r for r in rows if r["cell"] == name)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=BEFORE_RUN,DROPPED_RUN,KEPT_RUN")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    table, rule, cells = [], {}, []
    for name, (before_run, dropped_run, kept_run) in run_folders(args.sets, runs=3).items():
        n_end, n_right = end_answers(before_run)
        siamese = compare(run_failures(before_run, SIAMESE), run_failures(dropped_run, SIAMESE))
        base = run_failures(before_run, "fuse")
        variants = {
            "snn-xfeat alone, end answer -> no estimate": (
                siamese,
                run_failures(before_run, SIAMESE),
                run_failures(dropped_run, SIAMESE),
            ),
            "fuse, the curve left out there": (None, base, run_failures(dropped_run, "fuse")),
            "fuse, the curve kept as evidence (shipped)": (None, base, run_failures(kept_run, "fuse")),
        }
        for label, (rows, plain, other) in variants.items():
            rows = rows or compare(plain, other)
            table.append(
                {
                    "dataset": name,
                    "variant": label,
                    "end answers (right)": f"{n_end} ({n_right})",
                    **table_row(rows),
                    **delta(plain, other),
                }
            )
        dropped = compare(base, run_failures(dropped_run, "fuse"))
        cells += [{"dataset": name, **r} for r in dropped]
        rule[name] = all(cell(dropped, c)["mimic"] <= cell(dropped, c)["plain"] for c in ("grid", "clean", "night-s0.9"))
    result = {"rows": table, "cells": cells, "dropped_passes_rule": rule, "lands_for_fuse": all(rule.values())}
    for row in table:
        print(row)
    print("the curve left out of fuse passes the rule:", rule)
    finish("range_end", result, args.json, started)


if __name__ == "__main__":
    main()
