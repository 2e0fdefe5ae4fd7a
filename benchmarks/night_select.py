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
import time
from pathlib import Path
from typing import Any

import numpy as np
from night_fusion import MemoFusion, fail, fuse_all, load_members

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


def score_all(root: Path, wait: float = 0.0) -> list[dict[str, Any]]:
    """Every candidate's failure rate (%) per condition and its score on the stored members under ``root``.
    With ``wait`` > 0 a condition whose members are not stored yet is polled for every ``wait`` s
    (scoring the conditions already stored while ``night_members.py`` computes the others)."""
    cands = candidates()
    rates: list[dict[str, float]] = [{} for _ in cands]
    for cond in CONDITIONS:
        for i, (members, weighting, normalise, _) in enumerate(cands):
            stored = load_members(root / cond, list(members))
            while stored is None and wait > 0:
                time.sleep(wait)
                stored = load_members(root / cond, list(members))
            if stored is None:
                raise SystemExit(f"{root / cond}: members of {'|'.join(members)} missing")
            fused = MemoFusion(members="|".join(members), weighting=weighting, normalise=normalise)
            rates[i][cond] = fail(fuse_all(fused, stored))
        print(f"{root / cond}: scored", flush=True)
    return [
        {
            "members": "|".join(members),
            "weighting": weighting,
            "normalise": normalise,
            "fail_pct": r,
            "score": float(np.mean(list(r.values()))),
            "simplicity": simplicity,
        }
        for (members, weighting, normalise, simplicity), r in zip(cands, rates, strict=True)
    ]


def choose(rows: list[dict[str, Any]]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The rule: (the winner, the candidates allowed by the clean condition). ``rows[0]`` is today's fuse."""
    today = rows[0]
    allowed = [r for r in rows if r["fail_pct"]["clean"] <= today["fail_pct"]["clean"] + 1e-9]
    return min(allowed, key=lambda r: (round(r["score"], 9), r["simplicity"])), allowed


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("root", type=Path)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--wait", type=float, default=0.0, help="poll every WAIT s for members not stored yet")
    args = parser.parse_args()
    rows = score_all(args.root, args.wait)
    today = rows[0]
    best, allowed = choose(rows)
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
