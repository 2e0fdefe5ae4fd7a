"""What the night torch lights, measured on clean pixels: a member's votes from the lit region only (issue 21).

The synthetic night (``tralign.images.conditions.night``) lights a spot below the image centre; its beam falls to 1/4
at ``beam_radius`` (22 % of the half-diagonal at severity 0.9) and the rest of the image is left to shot noise. Which
part of the answer does the lit region hold? On the *clean* pairs, each keypoint member votes (1) with every keypoint,
(2) with the keypoints of both images inside that radius only (the spot at its mean position, ``(0.5 w, 0.6 h)``), (3)
with those outside it only. Against the member's own failures at night 0.9 (the robustness grid), (2) tells whether
the night failures are noise in the lit region (lit-only clean fails far less than at night) or geometry, the lit
region not holding the answer (lit-only clean fails about as often, or more). The truth only counts.

    python benchmarks/lit_region.py michigan stromovka --grid michigan=/work/runs/robustness-mimic/michigan \\
        --grid stromovka=/work/runs/robustness-mimic/stromovka --json docs/results/lit-region.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, error_or_inf, finish, machine, pin, run_cell, run_failures

MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5")
PROTOCOL = {"michigan": "all-pairs", "stromovka": "reference"}
REGIONS = ("every keypoint", "lit region only", "outside it only")


def lit(xy: Any, shape: tuple[int, ...], radius: float) -> Any:
    """Keypoints inside the radius where the night torch's beam falls to 1/4 (``conditions.night``'s geometry)."""
    import numpy as np

    h, w = shape[:2]
    r = np.hypot(xy[:, 0] - 0.5 * w, xy[:, 1] - 0.6 * h) / (0.5 * np.hypot(w, h))
    return r <= radius


def failures(dataset: str, spec: str) -> dict[str, list[float]]:

    from tralign.datasets import open_dataset
    from tralign.images.condition_params import night_params
    from tralign.methods import make_method

    radius = night_params(0.9, None).beam_radius
    aligner = make_method(spec)
    maps: dict[str, Any] = {}
    errors: dict[str, list[float]] = {r: [] for r in REGIONS}
    for pair in open_dataset(DATA / dataset, protocol=PROTOCOL[dataset]):
        map_img, live_img = pair.load(color=aligner.color)
        if pair.map_image.key not in maps:
            maps[pair.map_image.key] = aligner.prepare(map_img)
        a, b = maps[pair.map_image.key], aligner.prepare(live_img)
        inside_a, inside_b = lit(a.xy, map_img.shape, radius), lit(b.xy, live_img.shape, radius)
        for region, (ka, kb) in zip(REGIONS, ((None, None), (inside_a, inside_b), (~inside_a, ~inside_b)), strict=True):
            est = aligner.compare(a, b) if ka is None else aligner.compare(a.subset(ka), b.subset(kb))
            errors[region].append(error_or_inf(est.shift, pair.gt_shift))
    return errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="+", choices=sorted(PROTOCOL))
    parser.add_argument("--grid", action="append", default=[], help="NAME=RUN: the robustness run of the members")
    parser.add_argument("--json")
    args = parser.parse_args()
    pin()
    import numpy as np

    started = machine()
    grids = dict(item.split("=", 1) for item in args.grid)
    rows = []
    for dataset in args.datasets:
        for spec in MEMBERS:
            errors = failures(dataset, spec)
            row: dict[str, Any] = {"dataset": dataset, "member": spec, "pairs": len(errors[REGIONS[0]])}
            for region in REGIONS:
                e = np.asarray(errors[region])
                row[f"clean ({region}): failures"] = int((e > 35).sum())
                row[f"clean ({region}): median px"] = round(float(np.median(e)), 1)
            if dataset in grids:
                night = [f for pid, f in run_failures(grids[dataset], spec).items() if run_cell(pid) == "night-s0.9"]
                row["night 0.9 (every keypoint): failures"] = sum(night)
            rows.append(row)
            print(row)
    finish("lit_region", {"rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
