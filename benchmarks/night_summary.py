"""Summaries (the JSON shape of ``tralign summary --format json``) of stored member estimates and of
fusions of them, one file per condition, for the tables of docs/night.md.

    python benchmarks/night_summary.py /work/runs/members-strom --dataset stromovka \
        -m grief-star-brief -m grief-star-brief+lit -f "grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat" \
        --out docs/results/night-members-stromovka

writes ``docs/results/night-members-stromovka-<condition>.json``. Members come from
``night_members.py``; a fusion ``-f MEMBERS[;key=value...]`` (e.g. ``...|snn-xfeat;weighting=confidence``)
is computed offline from its members' stored estimates with ``FusedAligner.fuse``, exactly as
``tralign evaluate`` would fuse them. ``ms_per_pair`` is the mean of the members' own per-pair
times as measured when they ran (a fusion: their sum), on a shared, loaded machine.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from night_fusion import MemoFusion, fuse_all, load_members

THRESHOLD = 35.0


def summary_row(dataset: str, method: str, shifts: list[float | None], gts: list[float], ms: list[float]) -> dict[str, Any]:
    from common import error_or_inf

    err = np.array([error_or_inf(s, g) for s, g in zip(shifts, gts, strict=True)])
    found = np.isfinite(err)
    fails = err > THRESHOLD
    return {
        "dataset": dataset,
        "method": method,
        "group": "all",
        "n": len(err),
        "n_estimated": int(found.sum()),
        "mean": float(np.mean(err[found])) if found.any() else None,
        "median": float(np.median(err[found])) if found.any() else None,
        "fail_rate": float(fails.mean()),
        "n_fail": int(fails.sum()),
        "coverage": float(found.mean()),
        "ms_per_pair": float(np.mean(ms)) if ms else None,
    }


def parse_fusion(text: str) -> tuple[str, dict[str, str], str]:
    """``(members, fuse parameters, the spec as tralign names it)``."""
    members, *params = text.split(";")
    options = dict(p.split("=", 1) for p in params)
    spec = "fuse:members=" + members + "".join(f",{k}={v}" for k, v in options.items())
    return members, options, spec


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("root", type=Path)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("-m", "--method", action="append", default=[])
    parser.add_argument("-f", "--fusion", action="append", default=[])
    parser.add_argument("--out", type=Path, required=True, help="file stem: <stem>-<condition>.json")
    args = parser.parse_args()
    for folder in sorted(p for p in args.root.iterdir() if p.is_dir()):
        rows = []
        for spec in args.method:
            members = load_members(folder, [spec])
            if members is None:
                continue
            data = members[0].values()
            rows.append(
                summary_row(args.dataset, spec, [r["shift"] for r in data], [r["gt"] for r in data], [r["ms"] for r in data])
            )
        for text in args.fusion:
            members_text, options, spec = parse_fusion(text)
            members = load_members(folder, members_text.split("|"))
            if members is None:
                continue
            fused = fuse_all(MemoFusion(members=members_text, **options), members)
            ms = [sum(m[pid]["ms"] for m in members) for pid in members[0]]
            rows.append(summary_row(args.dataset, spec, [s for s, _, _ in fused.values()], [g for _, g, _ in fused.values()], ms))
        if rows:
            path = Path(f"{args.out}-{folder.name}.json")
            path.write_text(json.dumps(rows, indent=2) + "\n")
            print(path, len(rows), "rows")


if __name__ == "__main__":
    main()
