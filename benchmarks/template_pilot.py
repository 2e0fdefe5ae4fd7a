"""Pilot of ``template_lodo``: ``snn-xfeat`` with each ``template`` on one data set, clean or one condition.

    python benchmarks/template_pilot.py michigan all-pairs night:0.9      # or clean; stromovka reference ...

Prints the failures (``|error| > 35`` px or no estimate) of ``template=map`` (the default), ``live`` and
``both``, and the pairs each of the last two fixes / breaks against the default.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, is_failure

TEMPLATES = ("map", "live", "both")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("protocol")
    parser.add_argument("condition", help="clean, or NAME:SEVERITY")
    args = parser.parse_args()
    import numpy as np
    import torch

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.methods import make_method

    torch.set_num_threads(1)
    pairs = open_dataset(DATA / args.dataset, protocol=args.protocol)
    if args.condition != "clean":
        name, severity = args.condition.split(":")
        pairs = with_condition(pairs, name, severity=float(severity))
    aligners = {t: make_method(f"snn-xfeat:template={t}") for t in TEMPLATES}
    prepare = aligners["map"].prepare  # the template changes only the comparison
    maps: dict[str, object] = {}
    failed: dict[str, list[bool]] = {t: [] for t in TEMPLATES}
    for pair in pairs:
        map_img, live_img = pair.load(color=False)
        if pair.map_image.key not in maps:
            maps[pair.map_image.key] = prepare(map_img)
        live = prepare(live_img)
        for t, aligner in aligners.items():
            shift = aligner.compare(maps[pair.map_image.key], live).shift
            failed[t].append(is_failure(shift, pair.gt_shift, 35.0))
    base = np.array(failed["map"])
    for t in TEMPLATES:
        bad = np.array(failed[t])
        print(
            f"{args.dataset} {args.condition} template={t}: {int(bad.sum())} / {len(bad)} failures, "
            f"fixed / broken {int((base & ~bad).sum())} / {int((~base & bad).sum())}"
        )


if __name__ == "__main__":
    main()
