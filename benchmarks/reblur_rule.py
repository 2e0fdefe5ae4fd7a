"""The ``+reblur`` estimate on every pair of a data set, per condition, and the ``min_length`` rule (docs/reblur.md).

    python benchmarks/reblur_rule.py stromovka=../shared/data/stromovka michigan=../shared/data/michigan \
        --out docs/results/reblur

No aligner runs. For each set (all pairs: Stromovka 101, Michigan 330) and condition (clean; motion blur 0.3, 0.6,
0.9; night 0.9; seed 0 as in the robustness grid) the signed length (+: the map is blurred, -: the live image)
that :func:`tralign.methods.reblur.relative_blur` estimates, against the renderer's ``3 + 30 s`` px.

The rule (fixed before any aligner ran with the modifier): a set's ``min_length`` is the largest length estimated
on its clean pairs, rounded up to a whole px, so that ``+reblur`` is an exact no-op on every clean pair of the set
it was set on; each set's value is reported on the other set. Writes ``<out>-estimate.json`` (per set and
condition) and ``<out>-rule.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import named_folders

from tralign.datasets import open_dataset
from tralign.datasets.conditions import with_condition
from tralign.images.condition_params import motion_blur_params
from tralign.methods.reblur import reduced_linear, relative_blur

CONDITIONS = (("clean", None), ("motion-blur", 0.3), ("motion-blur", 0.6), ("motion-blur", 0.9), ("night", 0.9))


def signed_lengths(pairs: list[Any]) -> tuple[np.ndarray, float]:
    out, seconds = [], 0.0
    for pair in pairs:
        map_img, live_img = pair.load(False)
        start = time.perf_counter()
        side, length = relative_blur(reduced_linear(map_img), reduced_linear(live_img))
        seconds += time.perf_counter() - start
        out.append(length if side == "map" else -length)
    return np.asarray(out), 1000 * seconds / max(1, len(pairs))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sets", nargs="+", help="NAME=PATH")
    parser.add_argument("--out", type=Path, required=True, help="file stem")
    args = parser.parse_args()
    rows, rule = [], []
    for name, path in named_folders(args.sets, "data set").items():
        base = open_dataset(Path(path), protocol="all-pairs") if name == "michigan" else open_dataset(Path(path))
        for cond, sev in CONDITIONS:
            ds = base if sev is None else with_condition(base, cond, severity=sev)
            lengths, ms = signed_lengths([p for p in ds.pairs if p.gt_shift is not None])
            true = motion_blur_params(sev).length if cond == "motion-blur" and sev is not None else None
            q = np.percentile(lengths, [5, 50, 95])
            rows.append(
                {
                    "data set": name,
                    "condition": cond if sev is None else f"{cond}-{sev:g}",
                    "pairs": len(lengths),
                    "rendered length px": None if true is None else round(true, 1),
                    "map blurred %": round(100 * float(np.mean(lengths > 0)), 1),
                    "median px": round(float(q[1]), 1),
                    "5th pct px": round(float(q[0]), 1),
                    "95th pct px": round(float(q[2]), 1),
                    "largest length px": round(float(np.max(np.abs(lengths))), 1),
                    "ms per pair": round(ms, 1),
                }
            )
            print(rows[-1], flush=True)
            if sev is None:
                largest = float(np.max(np.abs(lengths)))
                rule.append({"data set": name, "clean pairs": len(lengths), "largest length px": round(largest, 2),
                             "min_length": math.ceil(largest)})  # fmt: skip
    for stem, data in (("estimate", rows), ("rule", rule)):
        Path(f"{args.out}-{stem}.json").write_text(json.dumps({"benchmark": f"reblur-{stem}", "rows": data}, indent=1) + "\n")


if __name__ == "__main__":
    main()
