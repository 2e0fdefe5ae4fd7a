"""Speed of the GRIEF descriptor against OpenCV's BRIEF, one thread, medians and ratios.

Usage: python benchmarks/grief_speed.py [--n-features 1600] [--repeat 15] [--comparisons grief-michigan] [--json out.json]

Both describe the same STAR keypoints (the strongest ``n_features`` of each bundled sample
image); detection is left out since it is the same for both. Rounds alternate BRIEF and
GRIEF on every image so that load changes on a shared machine hit both alike; the
numbers are medians over rounds of the total ms per image, and their ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2

from tralign.datasets import sample_path
from tralign.evaluation.runner import pin_threads
from tralign.images import load_image
from tralign.methods.features.grief import GriefExtractor, load_comparisons


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-features", type=int, default=1600)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--comparisons", default="grief-michigan")
    parser.add_argument("--json")
    args = parser.parse_args()
    pin_threads(1)
    star = cv2.xfeatures2d.StarDetector_create(maxSize=45, responseThreshold=0)
    images = []
    for path in sorted(sample_path().glob("season_*/*.jpg")):
        gray = load_image(path)
        kps = sorted(star.detect(gray, None), key=lambda kp: -kp.response)[: args.n_features]
        images.append((gray, kps))
    brief = cv2.xfeatures2d.BriefDescriptorExtractor_create(32)
    grief = GriefExtractor(load_comparisons(args.comparisons)[0])
    extractors = {"opencv-brief": brief, "grief": grief}
    rounds: dict[str, list[float]] = {name: [] for name in extractors}
    for _ in range(args.repeat):
        for name, extractor in extractors.items():
            start = time.perf_counter()
            for gray, kps in images:
                extractor.compute(gray, list(kps))
            rounds[name].append((time.perf_counter() - start) * 1000 / len(images))
    median = {name: statistics.median(times) for name, times in rounds.items()}
    n_kp = statistics.median(len(k) for _, k in images)
    result = {
        "n_images": len(images),
        "median_keypoints": n_kp,
        "ms_per_image": median,
        "grief_over_brief": median["grief"] / median["opencv-brief"],
        "repeat": args.repeat,
    }
    for name, ms in median.items():
        print(f"{name:14s} {ms:7.2f} ms per image ({n_kp:.0f} keypoints)")
    print(f"grief / opencv-brief = {result['grief_over_brief']:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
