"""Stored estimates of ``+deglare:clipped=C`` derived from those of ``+deglare`` and the plain member, image by image.

    python benchmarks/glare_gate.py /work/shared/data/stromovka --floor 0.005 --clipped 0.01 --out /work/runs/glare/mem-strom

The ``clipped`` gate only closes the gate of ``+deglare`` on images with fewer than ``C`` clipped
pixels, so for every image it processes the image either as ``+deglare`` (gate open under both)
or as the plain member (gate closed under the new rule). Every map and live image of each
condition folder under ``OUT`` is rendered and both gates are evaluated
(``tralign.methods.glare.passes_gate``); a pair whose two images are each processed as
``+deglare`` takes the stored ``+deglare`` row, a pair whose two images are each processed as the
plain member (the gate shut under the new rule, or shut under both) takes the plain row, and any
other pair is counted as *mixed* and computed for real (``night_members.run_one``). The result is
written as ``night_members.py`` would have written it, with ``"derived": true`` and the counts.
"""

from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path
from typing import Any

from night_members import Images, run_one, slug

from tralign.datasets import open_dataset
from tralign.datasets.conditions import with_condition
from tralign.evaluation.executors import set_up_evaluation_process
from tralign.methods.glare import passes_gate

BASE = ("grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat")
WINDOWS = ("", ",window=0.0625", ",window=0.25", ",window=0.03125")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--protocol", default=None)
    parser.add_argument("--floor", type=float, required=True)
    parser.add_argument("--clipped", type=float, default=0.01)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--severity", type=float, default=0.9)
    args = parser.parse_args()
    set_up_evaluation_process(1)
    base = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    report: dict[str, Any] = {}
    for folder in sorted(p for p in args.out.iterdir() if p.is_dir()):
        cond = folder.name.split("-0")[0] if folder.name != "clean" else "clean"
        ds = base if cond == "clean" else with_condition(base, cond, severity=args.severity)
        pairs = {p.id: p for p in ds.pairs if p.gt_shift is not None}
        images = Images()
        gates: dict[str, tuple[bool, bool]] = {}  # image key -> (old gate, new gate)

        def gate(ref: Any, gates: dict[str, tuple[bool, bool]] = gates, images: Images = images) -> tuple[bool, bool]:
            if ref.key not in gates:
                img = images.get(ref, False)
                gates[ref.key] = (passes_gate(img, args.floor), passes_gate(img, args.floor, clipped=args.clipped))
            return gates[ref.key]

        for member in BASE:
            plain_path = folder / f"{slug(member)}.pkl"
            for window in WINDOWS:
                old_spec = f"{member}+deglare:floor={args.floor:g}{window}"
                new_spec = f"{member}+deglare:floor={args.floor:g}{window},clipped={args.clipped:g}"
                old_path, new_path = folder / f"{slug(old_spec)}.pkl", folder / f"{slug(new_spec)}.pkl"
                if not old_path.exists() or not plain_path.exists() or new_path.exists():
                    continue
                old = pickle.loads(old_path.read_bytes())["rows"]
                plain = pickle.loads(plain_path.read_bytes())["rows"]
                rows, counts, mixed = {}, {"deglare": 0, "plain": 0, "mixed": 0}, []
                for pid in old:
                    pair = pairs[pid]
                    (mo, mn), (lo, ln) = gate(pair.map_image), gate(pair.live_image)
                    if mo == mn and lo == ln:
                        rows[pid], kind = old[pid], "deglare"
                    elif not mn and not ln:
                        rows[pid], kind = plain[pid], "plain"
                    else:
                        mixed.append(pair)
                        kind = "mixed"
                    counts[kind] += 1
                if mixed:
                    rows.update(run_one(new_spec, mixed, None, images)["rows"])
                result = {"spec": new_spec, "rows": rows, "derived": True, "counts": counts}
                new_path.write_bytes(pickle.dumps(result))
                report[f"{folder.name} {new_spec}"] = counts
                print(folder.name, new_spec, counts, flush=True)
        opened = sum(n for _, n in gates.values())
        report[f"{folder.name} images"] = {
            "images": len(gates),
            "open_old": sum(o for o, _ in gates.values()),
            "open_new": opened,
        }
        print(folder.name, report[f"{folder.name} images"], flush=True)
    (args.out / f"gate-clipped-{args.clipped:g}.json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
