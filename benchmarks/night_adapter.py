"""The XFeat descriptor adapter leave-one-data-set-out (docs/night.md, "A residual adapter on the
XFeat descriptors"), from stored member estimates, and the gate fixed before the evaluation.

    python benchmarks/night_adapter.py michigan:stromovka=/work/runs/adapter/mem-strom \\
        stromovka:michigan=/work/runs/adapter/mem-mich --out docs/results/night-adapter

``TRAINED:REPORTED=ROOT``: ``ROOT`` holds ``night_members.py`` output on the set REPORTED, clean and
night 0.9, of ``grief-xfeat:scale=0.5`` and ``grief-xfeat:scale=0.5,adapter=TRAINED`` (the adapter
trained on the other set). For each direction it writes ``<out>-<TRAINED>-to-<REPORTED>.json``
(the adapter against the plain member on the same pairs: failure rates, the 95 % paired-bootstrap
interval of the difference, fixed / broken and the one-sided exact McNemar p, H1: the adapter fails
less often, as ``night_lodo.compare``) and ``<out>-gate.json`` (the gate's verdict); with
``--in-sample NAME=ROOT`` also ``<out>-in-sample.json``, each adapter on its own training set (a
diagnostic, no gate input); with ``--versus NEW=OLD`` (e.g. ``michigan-v2=michigan``) also
``<out>-versus.json``: adapter NEW against adapter OLD on NEW's reported set (no gate input). With
``--fuse``, also ``<out>-fuse-<TRAINED>-to-<REPORTED>.json``: the offline fusion of the stored
members with the adapted member against today's members (``night_fusion``). Failure: ``|error| >
35 px`` or no estimate.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from night_lodo import compare, failures, write

BASE = "grief-xfeat:scale=0.5"
CONDITIONS = ("clean", "night-0.9")
GATE_P = 0.05
FUSE = ["grief-star-brief", BASE, "snn-xfeat"]


def adapted(trained: str) -> str:
    return f"{BASE},adapter={trained}"


def gate(rows: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """The verdict of docs/night.md's gate over the two directions' rows (``rows[direction][condition]``)."""

    def counts(row: dict[str, Any]) -> tuple[int, int]:
        fixed, broken = (int(v) for v in row["fixed / broken"].split("/"))
        return fixed, broken

    night = {d: counts(r["night-0.9"]) for d, r in rows.items()}
    clean = {d: counts(r["clean"]) for d, r in rows.items()}
    significant = [d for d, r in rows.items() if night[d][0] > night[d][1] and r["night-0.9"]["p (one-sided)"] < GATE_P]
    not_worse_night = all(f >= b for f, b in night.values())
    not_worse_clean = all(f >= b for f, b in clean.values())
    return {
        "night fixed / broken": {d: f"{f} / {b}" for d, (f, b) in night.items()},
        "clean fixed / broken": {d: f"{f} / {b}" for d, (f, b) in clean.items()},
        "significant at night (p < 0.05)": significant,
        "passes": bool(significant) and not_worse_night and not_worse_clean,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sets", nargs=2, help="TRAINED:REPORTED=ROOT, once per direction")
    parser.add_argument("--out", type=Path, required=True, help="file stem")
    parser.add_argument("--fuse", action="store_true", help="also the offline fusion with the adapted member")
    parser.add_argument(
        "--in-sample", action="append", default=[], help="NAME=ROOT: the adapter of NAME on NAME itself (diagnostic)"
    )
    parser.add_argument("--versus", action="append", default=[], help="NEW=OLD: adapter NEW against adapter OLD (no gate input)")
    args = parser.parse_args()
    in_sample = []
    for name, root in (s.split("=", 1) for s in args.in_sample):
        for cond in CONDITIONS:
            base, other = failures(Path(root), cond, [BASE], None), failures(Path(root), cond, [adapted(name)], None)
            in_sample.append({"trained and reported on": name, "condition": cond, **compare(base, other, ("plain", "adapter"))})
    if in_sample:
        write(f"{args.out}-in-sample.json", in_sample, {"benchmark": "night-adapter", "note": "in-sample: not a gate input"})
    directions = {tuple(key.split(":")): Path(root) for key, root in (s.split("=", 1) for s in args.sets)}
    by_direction: dict[str, dict[str, dict[str, Any]]] = {}
    for (trained, reported), root in directions.items():
        name = f"{trained}-to-{reported}"
        rows = []
        for cond in CONDITIONS:
            base = failures(root, cond, [BASE], None)
            other = failures(root, cond, [adapted(trained)], None)
            rows.append(
                {"trained on": trained, "reported on": reported, "condition": cond, **compare(base, other, ("plain", "adapter"))}
            )
            print(name, rows[-1], flush=True)
        by_direction[name] = {r["condition"]: r for r in rows}
        write(f"{args.out}-{name}.json", rows, {"benchmark": "night-adapter", "trained_on": trained, "reported_on": reported})
        if args.fuse:
            members = [adapted(trained) if m == BASE else m for m in FUSE]
            fused = []
            for cond in CONDITIONS:
                base = failures(root, cond, FUSE, "fixed")
                other = failures(root, cond, members, "fixed")
                fused.append(
                    {
                        "trained on": trained,
                        "reported on": reported,
                        "condition": cond,
                        **compare(base, other, ("fuse", "fuse with adapter")),
                    }
                )
                print(name, "fuse", fused[-1], flush=True)
            write(f"{args.out}-fuse-{name}.json", fused, {"trained_on": trained, "reported_on": reported, "members": members})
    versus = []
    for new, old in (s.split("=", 1) for s in args.versus):
        (reported, root), *_ = [(r, root) for (t, r), root in directions.items() if t == new]
        for cond in CONDITIONS:
            base, other = failures(root, cond, [adapted(old)], None), failures(root, cond, [adapted(new)], None)
            row = {"adapter": new, "against": old, "reported on": reported, "condition": cond}
            versus.append({**row, **compare(base, other, ("old", "new"))})
    if versus:
        write(f"{args.out}-versus.json", versus, {"benchmark": "night-adapter", "note": "no gate input"})
    verdict = gate(by_direction)
    print("gate:", verdict, flush=True)
    rows = [
        {
            "direction": d,
            "night fixed / broken": verdict["night fixed / broken"][d],
            "clean fixed / broken": verdict["clean fixed / broken"][d],
        }
        for d in by_direction
    ]
    write(f"{args.out}-gate.json", rows, {"benchmark": "night-adapter", "gate_p": GATE_P, **verdict})


if __name__ == "__main__":
    main()
