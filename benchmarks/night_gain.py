"""Night 0.9 with a brighter auto-gain target: how much the synthetic night's camera model decides.

The synthetic night (``tralign.images.conditions.night``) lifts a dark frame by auto-gain to a mean encoded
brightness of ``0.2 - 0.1 severity`` (11 % of white at 0.9). A real camera's auto-exposure may aim higher, mid-grey
being ~46 % of white encoded; more gain lifts the periphery's few photons and clips the torch's spot. This screen
renders every live image of both sets at night 0.9 with the grid's per-pair seed (the same noise, torch position and
jitter as the robustness grid's ``night-s0.9`` cell) at the default target and at 0.25 and 0.4, and counts the
failures of the default ``fuse`` and of its three members (their answers inside ``fuse``: ``Estimate.info``). Nothing is
chosen: it says how far the night results hold for another camera. Also: the share of clipped pixels (grey >= 250).

    python benchmarks/night_gain.py --json docs/results/night-gain.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, is_failure, machine, need_data, pin, table

PROTOCOL = {"michigan": "all-pairs", "stromovka": "reference"}
TARGETS: tuple[float | None, ...] = (None, 0.25, 0.4)
METHOD = "fuse"


def screen(dataset: str) -> list[dict[str, Any]]:
    import numpy as np

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import pair_seed
    from tralign.images.condition_params import night_params
    from tralign.images.conditions import night
    from tralign.methods import make_method

    aligner = make_method(METHOD)
    failures: dict[tuple[Any, str], int] = {}
    clipped: dict[Any, list[float]] = {t: [] for t in TARGETS}
    pairs = list(open_dataset(DATA / dataset, protocol=PROTOCOL[dataset]).pairs)
    for pair in pairs:
        map_img, live_img = pair.load(color=aligner.color)
        for target in TARGETS:
            # the grid's seed for this pair's night-s0.9 rendition (tralign.datasets.conditions.with_condition)
            rng = np.random.default_rng(pair_seed(pair.id, "night-s0.9", 0))
            live = night(live_img, rng, severity=0.9, target_mean=target)
            clipped[target].append(float(np.mean(live >= 250)))
            est = aligner.align(map_img, live)
            answers = {METHOD: est.shift, **{name: member[0] for name, member in est.info.get("members", {}).items()}}
            for name, shift in answers.items():
                failures[target, name] = failures.get((target, name), 0) + is_failure(shift, pair.gt_shift)
    rows = []
    for (target, name), count in failures.items():
        mean = night_params(0.9, target).target_mean
        rows.append(
            {
                "dataset": dataset,
                "auto-gain target (% of white)": round(100 * mean),
                "method": name,
                "pairs": len(pairs),
                "failures": count,
                "fail %": round(100 * count / len(pairs), 1),
                "median clipped %": round(100 * float(np.median(clipped[target])), 2),
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("datasets", nargs="*", default=["michigan", "stromovka"])
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args()
    need_data(*args.datasets)
    pin()
    started = machine()
    rows = [row for name in args.datasets for row in screen(name)]
    finish("night_gain", {"severity": 0.9, "rows": rows}, args.json, started)
    print(table(rows, list(rows[0])))


if __name__ == "__main__":
    main()
