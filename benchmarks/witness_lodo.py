"""Two witnesses that agree against ``fuse``: does their answer win (issue 21)?

``night_evidence`` found that on both sets few night-0.9 pairs are beyond every method once the Siamese member with
``template=both`` and ``ncc`` stand beside ``fuse``'s members, and that a choice between them is what is missing.
``ncc`` alone is wrong too often to be trusted (as a fourth member or where ``fuse`` is unsure it lost on both
sets), and so is each single method. This screens the simplest choice that needs neither a parameter nor a test of
darkness: two methods that are not ``fuse`` and fail in different ways (a learned dense correlation and a plain
intensity correlation) *agreeing with each other* are taken over ``fuse`` when ``fuse`` disagrees with both.

**The rule, written and committed before it was computed on either set.** Per rendition, with W1 =
``snn-xfeat:template=both`` and W2 = ``ncc``, their stored estimates from the robustness grid runs:

* if W1 and W2 both have an estimate, ``|W1 - W2| <= 35`` px (the failure threshold: "the same answer"), and
  ``fuse`` has no estimate or is more than 35 px from each of them, the answer is W1 (the better method of the two
  over the grid on both sets, with the sub-pixel refinement);
* otherwise the answer is ``fuse``'s.

No parameter is fitted, so there is nothing to tune on one set and carry to the other. (Where the idea came from:
``night_evidence``'s table, read on both sets. So this is not an out-of-sample test in the strict sense; it is
labelled so in the docs.) It becomes a default candidate only under the later screens' rule
(``mimic_lodo.confirmed_by_interval``): on each set clean no worse, fewer grid failures and no cell worse by more
than one rendition, and on at least one set the grid's pair-clustered interval entirely below zero. The night-0.9
cell is reported beside the goal (at most twice the clean failures).

    R=/work/runs; python benchmarks/witness_lodo.py \\
        michigan=$R/robustness-mimic/michigan,$R/template/michigan,$R/ncc/michigan \\
        stromovka=$R/robustness-mimic/stromovka,$R/template/stromovka,$R/ncc/stromovka --json docs/results/witness-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import finish, is_failure, machine, run_folders
from mimic_lodo import compare, confirmed_by_interval, grid_interval, interval_cell, no_loss

W1, W2 = "snn-xfeat:template=both", "ncc"
AGREE = 35.0


def estimates(run: str, method: str) -> tuple[dict[str, float], dict[str, float]]:
    """pair id -> estimate (NaN: no estimate) and pair id -> ground truth, of ``method`` in a run folder."""
    from tralign.evaluation.store import load_results

    frame = load_results(run)
    frame = frame[frame["method"] == method]
    ids = frame["pair_id"].tolist()
    return dict(zip(ids, frame["estimate"].to_numpy(float), strict=True)), dict(
        zip(ids, frame["gt"].to_numpy(float), strict=True)
    )


def overrides(fused: float, first: float, second: float) -> bool:
    """The rule of the module docstring for one rendition: whether the first witness's answer replaces ``fuse``'s."""
    if not (np.isfinite(first) and np.isfinite(second)) or abs(first - second) > AGREE:
        return False
    return not (np.isfinite(fused) and (abs(fused - first) <= AGREE or abs(fused - second) <= AGREE))


def failed(answer: float, truth: float) -> bool:
    return is_failure(answer, truth, 35.0)


def screen(name: str, default_run: str, template_run: str, ncc_run: str) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    fused, truth = estimates(default_run, "fuse")
    first, _ = estimates(template_run, W1)
    second, _ = estimates(ncc_run, W2)
    ids = sorted(set(fused) & set(first) & set(second))
    plain = {i: failed(fused[i], truth[i]) for i in ids}
    taken = {i: overrides(fused[i], first[i], second[i]) for i in ids}
    witnessed = {i: failed(first[i] if taken[i] else fused[i], truth[i]) for i in ids}
    overridden = sum(taken.values())
    rows = [{"dataset": name, **r} for r in compare(plain, witnessed)]
    cell = {r["cell"]: r for r in rows}
    summary = {
        "dataset": name,
        "renditions": len(ids),
        "overridden": overridden,
        "clean": f"{cell['clean']['plain']} -> {cell['clean']['mimic']}",
        "night 0.9": f"{cell['night-s0.9']['plain']} -> {cell['night-s0.9']['mimic']}",
        "night 0.9 goal: at most": 2 * cell["clean"]["mimic"],
        "glare 0.9": f"{cell['glare-s0.9']['plain']} -> {cell['glare-s0.9']['mimic']}",
        "grid (19 cells)": f"{cell['grid']['plain']} -> {cell['grid']['mimic']}",
        "fixed / broken": f"{cell['grid']['fixed']} / {cell['grid']['broken']}",
        "p (grid)": f"{cell['grid']['p']:.2g}",
        "worst cell": max((r["mimic"] - r["plain"], r["cell"]) for r in rows if r["cell"] != "grid")[1],
        "no_loss": no_loss(rows),
        **interval_cell(grid_interval(plain, witnessed)),
    }
    summary["_interval"] = grid_interval(plain, witnessed)
    return rows, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", help="NAME=DEFAULT_RUN,TEMPLATE_RUN,NCC_RUN (robustness run folders)")
    parser.add_argument("--json")
    args = parser.parse_args()
    started = machine()
    rows_by_set, summaries = {}, []
    for name, runs in run_folders(args.sets, runs=3).items():
        rows_by_set[name], summary = screen(name, *runs)
        summaries.append(summary)
    intervals = {s["dataset"]: s.pop("_interval") for s in summaries}
    verdict = confirmed_by_interval(rows_by_set, intervals)
    for s in summaries:
        s["default candidate"] = verdict
        print(s)
    cells = [r for rows in rows_by_set.values() for r in rows]
    finish("witness_lodo", {"rows": summaries, "cells": cells, "confirmed": verdict}, args.json, started)


if __name__ == "__main__":
    main()
