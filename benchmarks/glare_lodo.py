"""Leave-one-data-set-out measurement of ``+deglare`` (docs/glare.md), from stored member estimates.

    python benchmarks/glare_lodo.py stromovka=/work/runs/glare/mem-strom michigan=/work/runs/glare/mem-mich \
        --floors docs/results/glare-floor-rule.json --pairs michigan=/work/runs/glare/michigan-sample60.json \
        --out docs/results/glare

The members were stored by ``night_members.py`` with the floor of the *other* set's rule (a set's
``floor_rule`` in ``--floors``, written by ``glare_floor.py``: its largest clean-image floor, rounded up to 0.001). On each tuning
set T the rule of docs/glare.md picks, per member, one of: plain, ``+deglare`` at window 1/32,
1/16, 1/8 or 1/4, ``+deglare:mask=true`` (1/8) by the mean failure rate over glare 0.9 and fog 0.9
(ties to plain, then 1/8, 1/16, 1/4, 1/32, mask; each window with ``clipped=0.01``, the gate that
also needs 1 % clipped pixels, just after the same window without it). The pick is reported on the other set R against the
plain member per condition (clean, night, transition, fog, glare at 0.9), and the fusion of R's
members with T's picks against today's ``fuse`` on the same pairs. Failure: ``|error| > 35 px`` or
no estimate; intervals and one-sided exact McNemar p as ``night_lodo.compare``.

Writes ``<out>-members-<T>-to-<R>.json``, ``<out>-fuse-<T>-to-<R>.json``, ``<out>-screen-<R>.json``
(every candidate against plain on R, each condition stored) and ``<out>-select-<T>.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from common import is_failure, named_folders
from night_fusion import THRESHOLD, MemoFusion, fuse_all, load_members
from night_lodo import compare
from night_select import BASE

CONDITIONS = ("clean", "night-0.9", "transition-0.9", "fog-0.9", "glare-0.9")
SCORED = ("glare-0.9", "fog-0.9")  # where the gate opens; clean and night are unchanged on T by the gate's rule
#: candidate suffixes in tie-break order (simplest first); {f} is the floor the members were run with
CANDIDATES = (
    "",
    "+deglare:floor={f}",
    "+deglare:floor={f},clipped=0.01",
    "+deglare:floor={f},window=0.0625",
    "+deglare:floor={f},window=0.0625,clipped=0.01",
    "+deglare:floor={f},window=0.25",
    "+deglare:floor={f},window=0.25,clipped=0.01",
    "+deglare:floor={f},window=0.03125",
    "+deglare:floor={f},window=0.03125,clipped=0.01",
    "+deglare:floor={f},mask=true",
)


def failed(rows: dict[str, Any], ids: set[str] | None) -> dict[str, bool]:
    return {pid: is_failure(r["shift"], r["gt"], THRESHOLD) for pid, r in rows.items() if ids is None or pid.split("@")[0] in ids}


def member_rows(root: Path, cond: str, spec: str) -> dict[str, Any] | None:
    stored = load_members(root / cond, [spec])
    return None if stored is None else stored[0]


def restricted(rows: dict[str, Any], keep: set[str]) -> dict[str, Any]:
    return {pid: rows[pid] for pid in sorted(keep)}


def fused_failures(root: Path, cond: str, members: list[str], ids: set[str] | None) -> dict[str, bool] | None:
    stored = [member_rows(root, cond, m) for m in members]
    if any(s is None for s in stored):
        return None
    keep = set.intersection(*(set(s) for s in stored if s is not None))
    keep = {pid for pid in keep if ids is None or pid.split("@")[0] in ids}
    fused = fuse_all(MemoFusion(members="|".join(members)), [restricted(s, keep) for s in stored if s is not None])
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g, _) in fused.items()}


def select(root: Path, floor: float, ids: set[str] | None) -> dict[str, Any]:
    """Per member: every candidate's failure rate on the scored conditions and the pick."""
    out: dict[str, Any] = {}
    for member in BASE:
        rows = []
        for rank, suffix in enumerate(CANDIDATES):
            spec = member + suffix.format(f=floor)
            rates = {}
            for cond in SCORED:
                stored = member_rows(root, cond, spec)
                if stored is not None:
                    rates[cond] = 100 * float(np.mean(list(failed(stored, ids).values())))
            if len(rates) == len(SCORED):
                rows.append(
                    {
                        "candidate": (suffix.split(":")[0] + _label(suffix)) or "plain",
                        "rank": rank,
                        **rates,
                        "score": np.mean(list(rates.values())),
                    }
                )
        best = min(rows, key=lambda r: (round(r["score"], 6), r["rank"]))
        out[member] = {"pick": best["candidate"], "suffix": CANDIDATES[best["rank"]], "candidates": rows}
    return out


def _label(suffix: str) -> str:
    options = [o for o in suffix.partition(":")[2].split(",") if o and not o.startswith("floor")]
    return ":" + ",".join(options) if options else ""


def paired(
    root: Path, cond: str, plain_spec: str, spec: str, keep: set[str] | None, names: tuple[str, str]
) -> dict[str, Any] | None:
    """``compare`` of two stored members on the pairs both have (restricted to ``keep``), or None if one is missing."""
    plain, mod = member_rows(root, cond, plain_spec), member_rows(root, cond, spec)
    if plain is None or mod is None:
        return None
    a, b = failed(plain, keep), failed(mod, keep)
    common = set(a) & set(b)
    return compare({k: a[k] for k in common}, {k: b[k] for k in common}, names)


def write_select(out: str, tuned: str, sel: dict[str, Any]) -> None:
    rows = [
        {
            "member": m,
            **{k: (round(v, 2) if isinstance(v, float) else v) for k, v in c.items() if k != "rank"},
            "picked": c["candidate"] == s["pick"],
        }
        for m, s in sel.items()
        for c in s["candidates"]
    ]
    write(f"{out}-select-{tuned}.json", rows, {"tuned_on": tuned, "scored": list(SCORED)})
    print(tuned, {m: s["pick"] for m, s in sel.items()}, flush=True)


def report(out: str, tuned: str, reported: str, pick: dict[str, Any], root: Path, floor: float, keep: set[str] | None) -> None:
    """T's picks on R: each member against plain, and their fusion against today's fuse, per condition."""
    members_out, fuse_out = [], []
    chosen = [m + pick[m]["suffix"].format(f=floor) for m in BASE]
    for cond in CONDITIONS:
        for member, spec in zip(BASE, chosen, strict=True):
            row = paired(root, cond, member, spec, keep, ("plain", "pick"))
            if row is not None:
                members_out.append({"member": member, "pick": pick[member]["pick"], "condition": cond, **row})
        today, fused = fused_failures(root, cond, list(BASE), keep), fused_failures(root, cond, chosen, keep)
        if today is not None and fused is not None and chosen != list(BASE):
            common = set(today) & set(fused)
            fuse_out.append(
                {"condition": cond, **compare({k: today[k] for k in common}, {k: fused[k] for k in common}, ("fuse", "pick"))}
            )
    extra = {"tuned_on": tuned, "reported_on": reported, "members": chosen}
    write(f"{out}-members-{tuned}-to-{reported}.json", members_out, extra)
    write(f"{out}-fuse-{tuned}-to-{reported}.json", fuse_out, extra)
    for row in members_out + fuse_out:
        print(tuned, "->", reported, row, flush=True)


def screen(out: str, name: str, root: Path, floor: float, keep: set[str] | None) -> None:
    """Every candidate against the plain member on one set, every condition stored."""
    rows = []
    for member in BASE:
        for suffix in CANDIDATES[1:]:
            for cond in CONDITIONS:
                row = paired(root, cond, member, member + suffix.format(f=floor), keep, ("plain", "modified"))
                if row is not None:
                    rows.append({"member": member, "modifier": "+deglare" + _label(suffix), "condition": cond, **row})
    write(f"{out}-screen-{name}.json", rows, {"dataset": name, "floor": floor})


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sets", nargs=2, help="NAME=ROOT of night_members.py output, twice")
    parser.add_argument("--floors", type=Path, required=True)
    parser.add_argument("--pairs", action="append", default=[], help="NAME=JSON list of clean pair ids to use")
    parser.add_argument("--out", required=True)
    parser.add_argument(
        "--report-on",
        default=None,
        help="NAME=ROOT: report only on NAME, from ROOT on all its pairs (the picks still come from the sets' own roots)",
    )
    args = parser.parse_args()
    roots = named_folders(args.sets)
    ids = {name: set(json.loads(Path(p).read_text())) for name, p in (s.split("=", 1) for s in args.pairs)}
    rule = {row["data set"]: row for row in json.loads(args.floors.read_text())["rows"]}  # glare_floor.py
    names = list(roots)
    other = {names[0]: names[1], names[1]: names[0]}
    ran_with = {name: rule[other[name]]["floor_rule"] for name in names}  # a set's members ran with the other set's floor
    picks = {tuned: select(roots[tuned], ran_with[tuned], ids.get(tuned)) for tuned in names}
    reported_on = names
    if args.report_on:
        only, root = args.report_on.split("=", 1)
        roots[only], reported_on = Path(root), [only]
        ids.pop(only, None)
    else:
        for tuned in names:
            write_select(args.out, tuned, picks[tuned])
    for reported in reported_on:
        tuned = other[reported]
        report(args.out, tuned, reported, picks[tuned], roots[reported], ran_with[reported], ids.get(reported))
        screen(args.out, reported, roots[reported], ran_with[reported], ids.get(reported))


def write(path: str, rows: list[dict[str, Any]], extra: dict[str, Any]) -> None:
    """The shape of a benchmark JSON (``rows``), which docs/hooks.py's bench-table renders."""
    Path(path).write_text(json.dumps({"benchmark": "glare-lodo", **extra, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
