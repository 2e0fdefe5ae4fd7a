"""``ncc`` as the answer where ``fuse`` is unsure, its threshold chosen on one set and reported on the other (issue 21).

Why: at night 0.9 on Michigan 8 of the 330 pairs have no ``fuse`` member right (docs/night.md, "the
members' headroom"), and ``ncc`` (the map's centre strip slid over the live image: the one method
here that integrates over large areas) is right on 6 of them; as a fourth member with a fixed weight
its wrong answers outweighed the right ones on both sets. ``fuse``'s failures sit at low confidence
(its confidence is how much its fused curve's winning window stands out), so this screen lets
``ncc`` answer only where ``fuse`` itself says it is unsure: a gate that needs no test of darkness
and is the same for every condition.

**The rule** (written and committed before any ``ncc`` run of the grid was read; seen before it:
``fuse``'s confidences on the robustness grid's failures and successes at clean, night 0.9, glare
0.9 and motion blur 0.6 of both sets, and the pilot above, ``ncc`` at night 0.9 on Michigan):

* candidates: for T in 0.05, 0.10, 0.15, 0.20, 0.25, 0.30, the answer of a rendition is ``ncc``'s
  estimate where ``fuse`` has no estimate or a confidence below T, else ``fuse``'s (the default,
  ``fuse:mimic=0|1|1``, as the robustness grid ran it: /work/runs/robustness-mimic); where ``ncc``
  has no estimate either, "no estimate" (a failure);
* on the tuning set, drop every T whose clean failures exceed ``fuse``'s; of the rest the fewest
  failures over the grid's 19 cells (clean and the six conditions at 0.3, 0.6, 0.9) wins, ties to
  the smaller T (fewer answers changed); it must fail on fewer renditions than ``fuse``, else the
  set picks nothing;
* each pick is reported on the other set: per cell failures, renditions fixed / broken, one-sided
  exact McNemar p (H1: fewer failures), and over the grid with the pair-clustered bootstrap interval
  (every rendition of a pair resampled together, ``mimic_lodo.grid_interval``);
* a default would be built (``fuse:fallback=ncc@T``) only if both sets pick a T, each pick passes
  ``mimic_lodo.no_loss`` on the set it is reported on (clean no worse, grid fewer, no cell worse by
  more than one rendition), and on at least one set the pair-clustered interval of the grid's
  difference lies below zero. The default's T would be the smaller of the two picks. Otherwise
  nothing is built and the outcome is documented (docs/night.md).

    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/ncc ../shared/data/stromovka -m ncc
    tralign robustness run --threads 1 --jobs 2 -q --no-summary -o /work/runs/ncc ../shared/data/michigan \\
        --protocol all-pairs -m ncc
    python benchmarks/fallback_lodo.py michigan=/work/runs/robustness-mimic/michigan,/work/runs/ncc/michigan \\
        stromovka=/work/runs/robustness-mimic/stromovka,/work/runs/ncc/stromovka --json docs/results/fallback-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import is_failure, run_cell, run_folders
from mimic_lodo import compare, confirmed_by_interval, grid_interval, interval_cell, no_loss

THRESHOLDS = (0.05, 0.10, 0.15, 0.20, 0.25, 0.30)
FAIL_PX = 35.0


def answers(run: str | Path, method: str) -> dict[str, tuple[float, float, float]]:
    """pair id -> (estimate, confidence, ground truth) of ``method`` in a run folder (NaN: none)."""
    from tralign.evaluation.store import load_results

    frame = load_results(run)
    frame = frame[frame["method"] == method]
    rows = zip(frame["pair_id"], frame["estimate"], frame["confidence"], frame["gt"], strict=True)
    return {pid: (float(e), float(c), float(g)) for pid, e, c, g in rows}


def failed(estimate: float, gt: float) -> bool:
    return is_failure(estimate, gt, FAIL_PX)


def fallback_failures(
    fuse: dict[str, tuple[float, float, float]], ncc: dict[str, tuple[float, float, float]], threshold: float | None
) -> dict[str, bool]:
    """pair id -> failed, answering with ``ncc`` where ``fuse`` has no estimate or a confidence below ``threshold``
    (None: ``fuse`` everywhere)."""
    out = {}
    for pid in sorted(set(fuse) & set(ncc)):
        estimate, confidence, gt = fuse[pid]
        unsure = threshold is not None and (not estimate == estimate or not confidence >= threshold)
        out[pid] = failed(ncc[pid][0] if unsure else estimate, gt)
    return out


def count(flags: dict[str, bool], cell: str | None = None) -> int:
    return sum(f for pid, f in flags.items() if cell is None or run_cell(pid) == cell)


def pick(fuse: dict[str, bool], candidates: dict[float, dict[str, bool]]) -> float | None:
    """The tuning rule (module docstring)."""
    allowed = [t for t, flags in candidates.items() if count(flags, "clean") <= count(fuse, "clean")]
    if not allowed:
        return None
    best = min(allowed, key=lambda t: (count(candidates[t]), t))
    return best if count(candidates[best]) < count(fuse) else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=FUSE_RUN,NCC_RUN (robustness run folders of one data set)")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    folders = run_folders(args.sets, runs=2)
    plain, candidates = {}, {}
    for name, (fuse_run, ncc_run) in folders.items():
        fuse, ncc = answers(fuse_run, "fuse"), answers(ncc_run, "ncc")
        plain[name] = fallback_failures(fuse, ncc, None)
        candidates[name] = {t: fallback_failures(fuse, ncc, t) for t in THRESHOLDS}
    screen = [
        {
            "dataset": name,
            "threshold": "none (fuse)" if t is None else f"{t:.2f}",
            "clean": count(flags, "clean"),
            "night 0.9": count(flags, "night-s0.9"),
            "glare 0.9": count(flags, "glare-s0.9"),
            "grid (19 cells)": count(flags),
        }
        for name in folders
        for t, flags in [(None, plain[name]), *candidates[name].items()]
    ]
    picks = {name: pick(plain[name], candidates[name]) for name in folders}
    reported: dict[str, list[dict[str, Any]]] = {}
    intervals: dict[str, tuple[float, ...]] = {}
    rows = []
    for tuning, threshold in picks.items():
        target = next(n for n in folders if n != tuning)
        chosen = plain[target] if threshold is None else candidates[target][threshold]
        cells = compare(plain[target], chosen)
        interval = grid_interval(plain[target], chosen)
        if threshold is not None:
            reported[target], intervals[target] = cells, interval
        cell = {r["cell"]: r for r in cells}
        shown = (("clean", "clean"), ("night 0.9", "night-s0.9"), ("glare 0.9", "glare-s0.9"), ("grid", "grid"))
        rows.append(
            {
                "tuned_on": tuning,
                "reported_on": target,
                "threshold": "none" if threshold is None else f"{threshold:.2f}",
                **{c: f"{cell[k]['plain']} -> {cell[k]['mimic']}" for c, k in shown},
                "fixed / broken": f"{cell['grid']['fixed']} / {cell['grid']['broken']}",
                "p (grid)": f"{cell['grid']['p']:.2g}",
                **interval_cell(interval),
                "no_loss": threshold is not None and no_loss(cells),
                "interval_below_0": threshold is not None and interval[2] < 0,
            }
        )
    built = all(t is not None for t in picks.values()) and confirmed_by_interval(reported, intervals)
    for row in screen:
        print(row)
    for row in rows:
        print(row)
    print("picks:", picks, "build a default:", built)
    result = {
        "picks": {n: t for n, t in picks.items()},
        "screen": screen,
        "rows": rows,
        "cells": [{"dataset": n, **r} for n, cells in reported.items() for r in cells],
        "confirmed": built,
    }
    finish("fallback_lodo", result, args.json, started)
    if args.json:
        finish("fallback_lodo_screen", {"rows": screen}, str(args.json).replace(".json", "-screen.json"), started)


if __name__ == "__main__":
    main()
