"""Choose the confidence definitions and the fusion weights on ONE data set.

Runs every member once per pair, keeps its estimate, then scores

* candidate confidences per member by AURC (risk-coverage area, lower is better):
  ``distinct`` (the shipped definition, see tralign.evaluation.confidence) against
  ``share`` (winning votes / all votes, feature members) or ``peak`` (raw peak value, curves);
* fusion weight vectors (a grid over the members' relative weight) by failure rate.

Usage (leave-one-data-set-out: choose on one, report on the other):

    python benchmarks/fusion_choices.py ../shared/data/michigan --protocol all-pairs \
        --members "grief-star-brief|snn-xfeat" --out /tmp/choices-michigan.json

Prints one JSON object; the caller applies the choice made on one set to the other.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
from common import error_or_inf, is_failure, no_estimate

from tralign.datasets import open_dataset
from tralign.evaluation.confidence import risk_coverage
from tralign.evaluation.runner import pin_threads
from tralign.methods import make_method

THRESHOLD = 35.0
GRID = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--protocol", default=None)
    parser.add_argument("--members", default="grief-star-brief|snn-xfeat")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--normalise", default="share")
    args = parser.parse_args()
    pin_threads(1)
    options = {"protocol": args.protocol} if args.protocol else {}
    ds = open_dataset(args.dataset, **options)
    fused = make_method(f"fuse:members={args.members},normalise={args.normalise}")
    specs = fused.member_specs
    prepared: dict[str, tuple] = {}

    def prep(ref):
        if ref.key not in prepared:
            prepared[ref.key] = fused.prepare(ref.load(color=fused.color))
        return prepared[ref.key]

    pairs = [p for p in ds.pairs if p.gt_shift is not None]
    member_rows = {s: [] for s in specs}
    weight_sets = (
        [w for w in itertools.product(GRID, repeat=len(specs)) if w[0] == 1.0 or (w[0] == 0.0 and any(w[1:]))]
        if len(specs) > 1
        else [(1.0,)]
    )
    fused_fail = {w: 0 for w in weight_sets}
    fused_conf = {w: [] for w in weight_sets}
    for pair in pairs:
        a, b = prep(pair.map_image), prep(pair.live_image)
        estimates = [member.compare(pa, pb) for member, pa, pb in zip(fused.members, a, b, strict=False)]
        for spec, e in zip(specs, estimates, strict=False):
            found = not no_estimate(e.shift)
            share = e.n_inliers / e.n_matches if found and e.n_matches else (float(e.score) if found else -np.inf)
            member_rows[spec].append((error_or_inf(e.shift, pair.gt_shift), e.confidence if found else -np.inf, share))
        for w in weight_sets:
            fused.weights = np.asarray(w, float)
            e = fused.fuse(estimates)
            failed = is_failure(e.shift, pair.gt_shift, THRESHOLD)
            fused_fail[w] += failed
            fused_conf[w].append((-np.inf if no_estimate(e.shift) else e.confidence, failed))
    result: dict = {"dataset": str(args.dataset), "n": len(pairs), "members": {}, "weights": []}
    for spec, rows in member_rows.items():
        err = np.array([r[0] for r in rows])
        failed = ~(err <= THRESHOLD)
        result["members"][spec] = {
            "fail_rate": float(failed.mean()),
            "aurc_distinct": risk_coverage(np.array([r[1] for r in rows], float), failed).aurc,
            "aurc_share_or_peak": risk_coverage(np.array([r[2] for r in rows], float), failed).aurc,
        }
    for w in weight_sets:
        conf = np.array([c for c, _ in fused_conf[w]], float)
        failed = np.array([f for _, f in fused_conf[w]], bool)
        result["weights"].append(
            {"weights": list(w), "fail_rate": fused_fail[w] / len(pairs), "aurc": risk_coverage(conf, failed).aurc}
        )
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
