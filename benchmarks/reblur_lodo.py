"""Leave-one-data-set-out measurement of ``+reblur`` (docs/reblur.md), from the estimates ``reblur_members.py`` stored.

    python benchmarks/reblur_lodo.py stromovka=/work/runs/reblur/mem-strom michigan=/work/runs/reblur/mem-mich-all \
        --rule docs/results/reblur-rule.json --ran-with 5 \
        --fuse stromovka=/work/runs/robustness-now/stromovka --fuse michigan=/work/runs/robustness-now/michigan \
        --out docs/results/reblur

Each set T's ``min_length`` (``reblur_rule.py``: the largest length estimated on T's clean pairs, rounded up) is
reported on the other set R: each member with ``+reblur:min_length=<T's>`` against the plain member on R's pairs,
per condition (clean, motion blur 0.3 / 0.6 / 0.9, night 0.9). The members ran with ``min_length=--ran-with``
(at most both rule values); a pair whose length is below T's value takes the plain row, which is what
``+reblur`` computes there (the wrapped aligner's compare on the images as given).

A member *gains* (the rule for the fusion, fixed before the fusion was computed) if on both reported sets its mean
failure rate over the three motion-blur cells is lower with ``+reblur`` and neither clean nor night 0.9 is higher.
The fusion of R's members, the gaining ones with ``&reblur`` (offline, ``FusedAligner.fuse`` on the stored
estimates), is reported against today's ``fuse`` (its rows in the robustness grid's run folder, ``--fuse``: same
pairs, same renderings) and against the offline fusion of the plain members; when no member gains, the fusion
with all three members ``&reblur`` is reported for the record. Failure: ``|error| > 35 px`` or no estimate;
intervals and one-sided exact McNemar p as ``night_lodo.compare``.

Writes ``<out>-members-<T>-to-<R>.json``, ``<out>-fuse-<T>-to-<R>.json``, ``<out>-gate.json`` and
``<out>-cost.json`` (per member and set: ms per live frame of the plain member and what ``+reblur`` adds, medians
over the pairs of each condition, measured in the same pass).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from common import is_failure, named_folders, run_failures
from night_fusion import THRESHOLD, MemoFusion, fuse_all, load_members
from night_lodo import compare
from reblur_members import reblur_spec

BASE = ("grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat")
CONDITIONS = ("clean", "motion-blur-0.3", "motion-blur-0.6", "motion-blur-0.9", "night-0.9")
BLUR = ("motion-blur-0.3", "motion-blur-0.6", "motion-blur-0.9")


def composed(root: Path, cond: str, member: str, ran_with: float, min_length: float | None) -> dict[str, Any]:
    """pair id -> stored row of ``member`` (``min_length=None``) or of ``member+reblur:min_length=<min_length>``."""
    stored = load_members(root / cond, [member, reblur_spec(member, ran_with)])
    if stored is None:
        raise SystemExit(f"{root / cond}: {member} not stored")
    plain, reblur = stored
    if min_length is None:
        return plain
    return {
        pid: row if row["reblur_side"] is not None and row["reblur_length"] >= min_length else plain[pid]
        for pid, row in reblur.items()
    }


def failed(rows: dict[str, Any]) -> dict[str, bool]:
    return {pid: is_failure(r["shift"], r["gt"], THRESHOLD) for pid, r in rows.items()}


def members_report(root: Path, ran_with: float, min_length: float) -> list[dict[str, Any]]:
    out = []
    for member in BASE:
        for cond in CONDITIONS:
            plain, mod = composed(root, cond, member, ran_with, None), composed(root, cond, member, ran_with, min_length)
            acted = sum(mod[pid] is not plain[pid] for pid in plain)
            row = compare(failed(plain), failed(mod), ("plain", "+reblur"))
            out.append({"member": member, "min_length": min_length, "condition": cond, "acted": acted, **row})
    return out


def gains(rows: list[dict[str, Any]], member: str) -> bool:
    by = {r["condition"]: r for r in rows if r["member"] == member}
    blur_plain = np.mean([by[c]["plain fail %"] for c in BLUR])
    blur_mod = np.mean([by[c]["+reblur fail %"] for c in BLUR])
    kept = all(by[c]["+reblur fail %"] <= by[c]["plain fail %"] for c in ("clean", "night-0.9"))
    return bool(blur_mod < blur_plain and kept)


def fuse_report(
    root: Path, ran_with: float, min_length: float, reblurred: list[str], fuse_today: dict[str, bool]
) -> list[dict[str, Any]]:
    fused = MemoFusion(members="|".join(BASE))
    label = "fuse:members=" + "|".join(m + (f"&reblur:min_length={min_length:g}" if m in reblurred else "") for m in BASE)
    out = []
    for cond in CONDITIONS:
        plain = [composed(root, cond, m, ran_with, None) for m in BASE]
        mod = [composed(root, cond, m, ran_with, min_length if m in reblurred else None) for m in BASE]
        offline = {pid: is_failure(s, g, THRESHOLD) for pid, (s, g, _) in fuse_all(fused, plain).items()}
        variant = {pid: is_failure(s, g, THRESHOLD) for pid, (s, g, _) in fuse_all(fused, mod).items()}
        base = {pid: fuse_today[pid] for pid in variant}
        row = compare(base, variant, ("fuse", "variant"))
        row["offline plain fusion fail %"] = round(100 * float(np.mean(list(offline.values()))), 1)
        out.append(
            {
                "variant": label,
                "members with +reblur": " and ".join(reblurred),
                "min_length": min_length,
                "condition": cond,
                **row,
            }
        )
    return out


def cost(root: Path, ran_with: float, min_length: float) -> list[dict[str, Any]]:
    """ms per live frame, medians over each condition's pairs: the plain member (half the two images' preparation +
    its compare) and what ``+reblur`` adds to it (half the two images' extra preparation + its compare - the plain
    compare), over the pairs whose gate is shut (the estimate alone; shut in the run itself) and over those whose gate
    opens at ``min_length`` (estimate, blur, a second preparation)."""
    out = []
    for member in BASE:
        for cond in CONDITIONS:
            stored = load_members(root / cond, [member, reblur_spec(member, ran_with)])
            assert stored is not None
            plain, reblur = stored
            frame = [r["prep_ms"] / 2 + r["compare_ms"] for r in plain.values()]
            added = {pid: r["extra_prep_ms"] / 2 + r["reblur_compare_ms"] - plain[pid]["compare_ms"] for pid, r in reblur.items()}
            opened = [pid for pid, r in reblur.items() if r["reblur_side"] is not None and r["reblur_length"] >= min_length]
            shut = [pid for pid, r in reblur.items() if r["reblur_side"] is None]
            out.append(
                {
                    "member": member,
                    "condition": cond,
                    "min_length": min_length,
                    "gate open %": round(100 * len(opened) / len(reblur), 1),
                    "plain ms/frame": round(float(np.median(frame)), 1),
                    "added ms gate shut": _median([added[p] for p in shut]),
                    "added ms gate open": _median([added[p] for p in opened]),
                }
            )
    return out


def _median(values: list[float]) -> float | str:
    return round(float(np.median(values)), 1) if values else "-"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sets", nargs=2, help="NAME=ROOT of reblur_members.py output, twice")
    parser.add_argument("--rule", type=Path, required=True)
    parser.add_argument("--ran-with", type=float, required=True)
    parser.add_argument("--fuse", action="append", default=[], help="NAME=robustness run folder with today's fuse rows")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    roots = named_folders(args.sets)
    runs = named_folders(args.fuse)
    rule = {row["data set"]: float(row["min_length"]) for row in json.loads(args.rule.read_text())["rows"]}
    names = list(roots)
    other = {names[0]: names[1], names[1]: names[0]}
    if any(rule[n] < args.ran_with for n in names):
        raise SystemExit(f"the members ran with min_length {args.ran_with}, above a rule value {rule}")
    reports = {}
    for reported in names:
        tuned = other[reported]
        rows = members_report(roots[reported], args.ran_with, rule[tuned])
        reports[reported] = rows
        write(f"{args.out}-members-{tuned}-to-{reported}.json", rows, {"tuned_on": tuned, "reported_on": reported})
        for r in rows:
            print(tuned, "->", reported, r, flush=True)
    gaining = [m for m in BASE if all(gains(reports[n], m) for n in names)]
    gate = [{"member": m, **{f"gains on {n}": gains(reports[n], m) for n in names}, "gains": m in gaining} for m in BASE]
    write(f"{args.out}-gate.json", gate, {"rule": "mean motion-blur fail % lower, clean and night-0.9 not higher, on both sets"})
    print("gaining members:", gaining, flush=True)
    for reported in names:
        tuned = other[reported]
        if reported in runs:
            today = run_failures(runs[reported], "fuse", THRESHOLD)
            rows = fuse_report(roots[reported], args.ran_with, rule[tuned], gaining or list(BASE), today)
            extra = {"tuned_on": tuned, "reported_on": reported, "gaining": gaining}
            write(f"{args.out}-fuse-{tuned}-to-{reported}.json", rows, extra)
            for r in rows:
                print("fuse", tuned, "->", reported, r, flush=True)
    costs = [{"data set": n, **row} for n in names for row in cost(roots[n], args.ran_with, rule[other[n]])]
    write(f"{args.out}-cost.json", costs, {"ran_with": args.ran_with})


def write(path: str, rows: list[dict[str, Any]], extra: dict[str, Any]) -> None:
    """The shape of a benchmark JSON (``rows``), which docs/hooks.py's bench-table renders."""
    Path(path).write_text(json.dumps({"benchmark": "reblur-lodo", **extra, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
