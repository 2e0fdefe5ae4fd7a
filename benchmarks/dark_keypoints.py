"""What each detector returns on a dark image (issue 21: "detectors that adapt their threshold to image
contrast so that a dark image still yields its N strongest keypoints; check each detector's behaviour
on dark input").

For each feature method's default preset, on every k-th distinct live image of a set, clean and at synthetic
night 0.9 (grey, as the aligners load it): the keypoints the aligner keeps (its ``prepare``, after its
own top-N cut) against its N, and the share of them whose *local exposure* (``+lit``'s
``local_exposure``: the grey image blurred with a Gaussian of 16 px) is below 16 grey levels, where
STAR/BRIEF's matches at night are at chance level (docs/night.md, ``+lit``). A detector whose
threshold starves on dark input shows fewer than N keypoints at night; one that spends its budget on
shot noise shows a high dark share. Nothing is chosen here; it is a measurement of the detectors.

    python benchmarks/dark_keypoints.py ../shared/data/michigan --protocol all-pairs --every 2 \\
        --json docs/results/dark-keypoints-michigan.json
    python benchmarks/dark_keypoints.py ../shared/data/stromovka --every 4 --json docs/results/dark-keypoints-stromovka.json
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

METHODS = (
    "grief-star-brief",
    "grief-xfeat:scale=0.5",
    "star-brief",
    "agast-brief",
    "orb",
    "sift",
    "brisk",
    "akaze",
    "kaze",
    "grief-aliked-lightglue:scale=0.5",
)
DARK_LEVEL = 16.0  # grey levels: +lit's default `level`
SIGMA = 16.0  # px: +lit's default `sigma`


def main() -> None:
    from common import finish, machine

    from tralign import load_method
    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.methods.exposure import local_exposure

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--protocol")
    parser.add_argument("--every", type=int, default=4, help="every k-th distinct live image")
    parser.add_argument("--json")
    args = parser.parse_args()

    started = machine()
    base = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    views = {"clean": base, "night-0.9": with_condition(base, "night", severity=0.9)}
    # all-pairs layouts use a live image in many pairs: the first pair of each distinct one, and the
    # night rendition of the same pairs (a rendition is per pair, so its image keys all differ)
    first: dict[str, str] = {}
    for pair in base.pairs:
        first.setdefault(pair.live_image.key, pair.id)
    chosen = set(list(first.values())[:: args.every])
    images = {
        name: [p.live_image.load(color=False) for p in ds.pairs if p.id.split("@")[0] in chosen] for name, ds in views.items()
    }
    rows = []
    for spec in METHODS:
        aligner = load_method(spec).method
        n_features = aligner.feature_config.n_features
        for name, grays in images.items():
            kept, dark = [], []
            for gray in grays:
                feats = aligner.prepare(gray)
                xy = np.round(np.asarray(feats.xy)).astype(int)
                exposure = local_exposure(gray, SIGMA)
                h, w = gray.shape
                inside = exposure[np.clip(xy[:, 1], 0, h - 1), np.clip(xy[:, 0], 0, w - 1)] if len(xy) else np.zeros(0)
                kept.append(len(xy))
                dark.append(float(np.mean(inside < DARK_LEVEL)) if len(xy) else float("nan"))
            rows.append(
                {
                    "dataset": base.name,
                    "method": spec,
                    "condition": name,
                    "images": len(grays),
                    "N": n_features,
                    "kept_min": int(min(kept)),
                    "kept_median": int(np.median(kept)),
                    "images_below_N": int(sum(k < n_features for k in kept)),
                    "dark_share_median": round(float(np.nanmedian(dark)), 3),
                    "image_dark_share_median": round(
                        float(np.median([np.mean(local_exposure(g, SIGMA) < DARK_LEVEL) for g in grays])), 3
                    ),
                }
            )
            print(rows[-1], flush=True)
    finish("dark-keypoints", {"rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
