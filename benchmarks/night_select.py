"""Apply the default-selection rule of docs/night.md to stored member estimates of ONE data set.

    python benchmarks/night_select.py /work/runs/members-strom --json docs/results/night-select-stromovka.json

Candidates: the three members of today's ``fuse``, each with or without ``+lit`` (8 member sets), x
``weighting`` (fixed, confidence, confidence2) x ``normalise`` (share, peak). Score: the mean failure
rate over clean and the six conditions at 0.9; candidates worse than today's ``fuse`` (same members,
fixed, share: the first candidate) on clean are dropped; lowest score wins, ties to the simpler.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
from night_fusion import fail, fuse_all, load_members

from tralign.methods.fusion import FusedAligner

BASE = ("grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat")
CONDITIONS = ("clean", "night-0.9", "transition-0.9", "fog-0.9", "motion-blur-0.9", "glare-0.9", "jpeg-0.9")
WEIGHTINGS = ("fixed", "confidence", "confidence2")
NORMALISE = ("share", "peak")


def candidates() -> list[tuple[tuple[str, ...], str, str, int]]:
    out = []
    for lit in itertools.product((False, True), repeat=3):
        members = tuple(m + ("+lit" if flag else "") for m, flag in zip(BASE, lit, strict=True))
        for w_rank, weighting in enumerate(WEIGHTINGS):
            for n_rank, normalise in enumerate(NORMALISE):
                out.append((members, weighting, normalise, sum(lit) * 100 + w_rank * 10 + n_rank))
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("root", type=Path)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    for members, weighting, normalise, simplicity in candidates():
        spec = "|".join(members)
        rates = {}
        for cond in CONDITIONS:
            stored = load_members(args.root / cond, list(members))
            if stored is None:
                raise SystemExit(f"{args.root / cond}: members of {spec} missing")
            rates[cond] = fail(fuse_all(FusedAligner(members=spec, weighting=weighting, normalise=normalise), stored))
        rows.append(
            {
                "members": spec,
                "weighting": weighting,
                "normalise": normalise,
                "fail_pct": rates,
                "score": float(np.mean(list(rates.values()))),
                "simplicity": simplicity,
            }
        )
    today = rows[0]
    allowed = [r for r in rows if r["fail_pct"]["clean"] <= today["fail_pct"]["clean"] + 1e-9]
    best = min(allowed, key=lambda r: (round(r["score"], 9), r["simplicity"]))
    for r in sorted(rows, key=lambda r: r["score"]):
        flag = "*" if r is best else ("x" if r not in allowed else " ")
        cells = " ".join(f"{r['fail_pct'][c]:5.1f}" for c in CONDITIONS)
        print(f"{flag} {r['score']:5.2f} | {cells} | {r['members']:<58} {r['weighting']:<11} {r['normalise']}")
    print("conditions:", " ".join(CONDITIONS))
    print("chosen:", best["members"], best["weighting"], best["normalise"])
    if args.json:
        args.json.write_text(
            json.dumps({"root": str(args.root), "chosen": best, "today": today, "candidates": rows}, indent=1) + "\n"
        )


if __name__ == "__main__":
    main()
