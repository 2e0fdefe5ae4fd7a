"""A coarser XFeat scale at night, and the per-pair dark-share switch ``+darkscale`` (docs/night.md,
"A coarser XFeat scale at night"), leave-one-data-set-out, from stored member estimates.

    python benchmarks/night_scale.py stats ../shared/data/michigan --protocol all-pairs --out runs/scale/stats-michigan.json
    python benchmarks/night_scale.py report michigan=runs/mem-mich stromovka=runs/mem-strom \\
        --stats michigan=runs/scale/stats-michigan.json --stats stromovka=runs/scale/stats-stromovka.json \\
        --out docs/results/night-scale

The member estimates come from ``night_members.py`` (``-m grief-xfeat:scale=S`` for every S of
``SCALES``, clean and night 0.9; the switch as ``-m grief-xfeat:scale=0.5+darkscale:scale=S,dark=T``,
which exists at commit 7c54860 only: the modifier was removed after it lost out of sample).
``stats`` writes each image's dark share (the fraction of grey pixels at 0-2 grey levels) and mean
grey level, clean (map and live images) and night 0.9 (the rendered live images).

``report`` applies the rule of docs/night.md on each set T: the *gate* (a scale S < 0.5 that fixes
more night pairs than it breaks against ``scale=0.5``, one-sided exact McNemar p < 0.10; the one
with the lowest night failure, ties to the larger scale) and, for a set that passes, the switch's
threshold (the midpoint of the largest clean and the smallest night dark share of T, two
decimals). It writes ``<out>-screen-<T>.json`` (every scale against 0.5, clean and night),
``<out>-share.json`` (the dark-share and exposure summary per set) and, for each set that passes,
``<out>-lodo-<T>-to-<R>.json`` (the switch tuned on T against ``scale=0.5`` on R). Failure:
``|error| > 35 px`` or no estimate; intervals and tests as ``night_lodo.compare``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from common import named_folders
from night_fusion import load_members
from night_lodo import compare, failures, write

BASE = "grief-xfeat:scale=0.5"
FINER = "grief-xfeat"  # scale 1
SCALES = (0.4, 0.35, 0.3, 0.25)
GATE_P = 0.10
DARK_LEVEL = 2


def image_stats(dataset: Path, protocol: str | None) -> dict[str, list[dict[str, Any]]]:
    """Per image: dark share and mean grey level, of the clean images and of the night-0.9 live images."""
    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition

    base = open_dataset(dataset, **({"protocol": protocol} if protocol else {}))
    out: dict[str, list[dict[str, Any]]] = {}
    for cond in ("clean", "night-0.9"):
        ds = base if cond == "clean" else with_condition(base, "night", severity=0.9)
        seen: dict[str, dict[str, Any]] = {}
        for pair in ds.pairs:
            refs = [pair.map_image, pair.live_image] if cond == "clean" else [pair.live_image]
            for ref in refs:
                if ref.key not in seen:
                    gray = ref.load(color=False)
                    seen[ref.key] = {
                        "image": ref.key,
                        "dark share": float(np.mean(gray <= DARK_LEVEL)),
                        "mean": float(gray.mean()),
                    }
        out[cond] = list(seen.values())
    return out


def gate(root: Path) -> tuple[float | None, list[dict[str, Any]]]:
    """T's scale by the gate (None: no scale passes) and the screen's rows."""
    rows, passed = [], []
    for cond in ("clean", "night-0.9"):
        base = failures(root, cond, [BASE], None)
        if load_members(root / cond, [FINER]) is not None:  # the full resolution, for context (not in the gate)
            row = compare(base, failures(root, cond, [FINER], None), ("scale=0.5", "other"))
            rows.append({"scale": 1.0, "condition": cond, **row})
        for scale in SCALES:
            row = compare(base, failures(root, cond, [f"grief-xfeat:scale={scale:g}"], None), ("scale=0.5", "other"))
            rows.append({"scale": scale, "condition": cond, **row})
            fixed, broken = (int(x) for x in row["fixed / broken"].split(" / "))
            if cond == "night-0.9" and fixed > broken and row["p (one-sided)"] < GATE_P:
                passed.append((row["other fail %"], -scale))
    return (-min(passed)[1] if passed else None), rows


def threshold(stats: dict[str, list[dict[str, Any]]]) -> float:
    """The midpoint between the largest clean and the smallest night dark share, two decimals."""
    clean = max(r["dark share"] for r in stats["clean"])
    night = min(r["dark share"] for r in stats["night-0.9"])
    return round((clean + night) / 2, 2)


def share_rows(name: str, stats: dict[str, list[dict[str, Any]]], dark: float | None) -> list[dict[str, Any]]:
    rows = []
    for cond, images in stats.items():
        share = np.array([r["dark share"] for r in images])
        mean = np.array([r["mean"] for r in images])
        rows.append(
            {
                "data set": name,
                "images": "clean (map and live)" if cond == "clean" else "night-0.9 (live)",
                "n": len(images),
                "dark share min / median / max %": " / ".join(f"{100 * v:.1f}" for v in np.percentile(share, [0, 50, 100])),
                "mean grey min / median / max": " / ".join(f"{v:.0f}" for v in np.percentile(mean, [0, 50, 100])),
                "at or above Michigan's threshold": "-" if dark is None else f"{int(np.sum(share >= dark))} of {len(images)}",
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    st = sub.add_parser("stats")
    st.add_argument("dataset", type=Path)
    st.add_argument("--protocol", default=None)
    st.add_argument("--out", type=Path, required=True)
    rep = sub.add_parser("report")
    rep.add_argument("sets", nargs=2, help="NAME=ROOT of night_members.py output, twice")
    rep.add_argument("--stats", action="append", required=True, help="NAME=FILE of `stats`, per set")
    rep.add_argument("--out", type=Path, required=True, help="file stem")
    args = parser.parse_args()
    if args.command == "stats":
        args.out.write_text(json.dumps(image_stats(args.dataset, args.protocol)) + "\n")
        return
    roots = named_folders(args.sets)
    stats = {name: json.loads(Path(f).read_text()) for name, f in (s.split("=", 1) for s in args.stats)}
    chosen: dict[str, Any] = {}
    for name, root in roots.items():
        scale, rows = gate(root)
        chosen[name] = None if scale is None else {"scale": scale, "dark": threshold(stats[name])}
        write(f"{args.out}-screen-{name}.json", rows, {"dataset": name, "gate_p": GATE_P, "chosen": chosen[name]})
        print(name, "->", chosen[name], flush=True)
    michigan = chosen.get("michigan")
    shares = [r for n in roots for r in share_rows(n, stats[n], None if michigan is None else michigan["dark"])]
    write(f"{args.out}-share.json", shares, {"dark_level": DARK_LEVEL})
    for tuned, reported in (tuple(roots), tuple(reversed(list(roots)))):
        pick = chosen[tuned]
        if pick is None:
            continue
        spec = f"{BASE}+darkscale:scale={pick['scale']:g},dark={pick['dark']:g}"
        lodo = []
        for on, cond in ((r, c) for r in (reported, tuned) for c in ("clean", "night-0.9")):
            base = failures(roots[on], cond, [BASE], None)
            lodo.append(
                {
                    "reported on": on if on == reported else f"{on} (tuning set, in-sample)",
                    "condition": cond,
                    "member": spec,
                    **compare(base, failures(roots[on], cond, [spec], None), ("scale=0.5", "switch")),
                }
            )
            print(tuned, "->", reported, lodo[-1], flush=True)
        write(f"{args.out}-lodo-{tuned}-to-{reported}.json", lodo, {"tuned_on": tuned, "reported_on": reported, "pick": pick})


if __name__ == "__main__":
    main()
