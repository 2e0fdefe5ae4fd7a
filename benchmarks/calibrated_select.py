"""Pick the most trustworthy member per pair instead of summing their evidence (issue 21).

night_headroom.py shows that a rule choosing one of today's three members' answers per pair
could fail less often than ``fuse`` in every cell (its floor, the pairs with no member right, is
8 / 12 at night 0.9 on Michigan / Stromovka against ``fuse``'s 12 / 20), though ``fuse`` also
gets right some pairs no member gets right. The members' raw confidences are on different
scales (vote shares, peak distinctness), so a choice needs them calibrated: here, per member, an
isotonic fit of "|error| <= 35 px" on the raw confidence.

The rule, written and committed before any selection result was computed (seen before: the
members' failures, ``fuse``'s, the oracle counts of night_headroom.py, and the night-weights
screen):

* candidate (one, no other parameter): per pair, the answer of the member with the highest
  calibrated probability of being right ("no estimate": probability 0; ties: member order
  grief-star-brief, grief-xfeat:scale=0.5, snn-xfeat; all three without an estimate: no
  estimate). Calibration: for each member, ``scipy.optimize.isotonic_regression`` (increasing) of
  right / wrong on the raw confidence over the tuning set's clean and night-0.9 pairs together
  (tied confidences averaged first);
* fitted on Michigan and reported on Stromovka, and the reverse, for clean and night 0.9,
  against today's ``fuse`` on the same pairs: failures, pairs fixed / broken, one-sided exact
  McNemar p (H1: fails less often);
* a candidate for the default only if it fails no more often than ``fuse`` in any of the four
  reported cells and has p < 0.05 at night in at least one; then it would be built and the grid
  re-run.

    python benchmarks/calibrated_select.py michigan=/work/runs/cheapfuse/mem-mich stromovka=/work/runs/cheapfuse/mem-strom \
        --json docs/results/calibrated-select.json
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cheap_fuse import CONDITIONS, THRESHOLD, load
from multiscale_fuse import fused_failures, paired
from night_headroom import MEMBERS


def _right(row: dict) -> bool:
    from common import is_failure

    return not is_failure(row["shift"], row["gt"], THRESHOLD)


def calibration(folder: Path, key: str) -> tuple[np.ndarray, np.ndarray]:
    """``(confidences, P(right))`` knots of one member's isotonic fit on one set (every condition)."""
    from scipy.optimize import isotonic_regression

    conf, right = [], []
    for cond in CONDITIONS:
        for row in load(folder / cond / f"{key}.pkl").values():
            if row["shift"] is not None and row.get("confidence") is not None:
                conf.append(float(row["confidence"]))
                right.append(float(_right(row)))
    c, r = np.asarray(conf), np.asarray(right)
    knots, inverse, counts = np.unique(c, return_inverse=True, return_counts=True)
    means = np.bincount(inverse, weights=r) / counts
    fitted = isotonic_regression(means, weights=counts, increasing=True).x
    return knots, fitted


def probability(row: dict, knots: np.ndarray, fitted: np.ndarray) -> float:
    if row["shift"] is None or row.get("confidence") is None:
        return 0.0
    return float(np.interp(float(row["confidence"]), knots, fitted))


def selected_failures(tune: Path, report: Path, cond: str) -> dict[str, bool]:
    fits = {spec: calibration(tune, key) for spec, key in MEMBERS.items()}
    stored = {spec: load(report / cond / f"{key}.pkl") for spec, key in MEMBERS.items()}
    out = {}
    for pid in stored["grief-star-brief"]:
        probs = [probability(stored[spec][pid], *fits[spec]) for spec in MEMBERS]
        best = int(np.argmax(probs))  # first maximum: member order on ties
        row = stored[list(MEMBERS)[best]][pid]
        out[pid] = not (probs[best] > 0 and _right(row))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=FOLDER of stored members (FOLDER/clean, FOLDER/night-0.9)")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine, named_folders

    started = machine()
    roots = named_folders(args.sets)
    rows = []
    for tune, report in itertools.permutations(roots):
        for cond in CONDITIONS:
            fuse = fused_failures(roots[report] / cond, None)
            chosen = selected_failures(roots[tune], roots[report], cond)
            base, other, fixed, broken, p = paired(fuse, chosen)
            rows.append(
                {
                    "calibrated_on": tune,
                    "reported_on": report,
                    "condition": cond,
                    "n": len(base),
                    "fuse_failures": int(sum(base)),
                    "selection_failures": int(sum(other)),
                    "fixed": fixed,
                    "broken": broken,
                    "p_better": p,
                }
            )
    for row in rows:
        print(row)
    finish("calibrated-select", {"rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
