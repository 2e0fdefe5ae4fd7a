"""The default ``fuse`` and its members on 4:3 views of the two 8:3 (1024x384) data sets.

No annotated 4:3 data exists, so each image (map and live alike) is cut to its centre 512x384 (columns
256..767): a 4:3 view of the same scene at the same pixel scale, with half the horizontal field of view. The ground
truth shift is unchanged in pixels, but a pair whose |gt| is large loses overlap (over 256 px, more than half of the
crop); those pairs are counted like any other, and how many there are is reported (``wide_gt``). Views:

* ``1024x384``: the image as given (the reference, as docs/results/resolution.json);
* ``512x384``: the centre crop;
* ``640x480``: the crop resized (``cv2.INTER_LINEAR``) by 1.25, a common robot camera's size;
* ``1024x768``: the crop resized by 2: 4:3 at the data sets' width, so a parameter in absolute pixels or relative to
  the width has its 1024 px value;
* ``1024x384pad``: the crop in the middle of a black 1024x384 image: the crop's view at the data sets' size and
  aspect, so what it loses against ``1024x384`` is the lost view alone (plus the black border's own edges).

The ground truth and the failure threshold are scaled by the view's factor ``f`` (1, 1, 1.25, 2, 1); a pair fails
with no estimate or ``|shift - f gt| > 35 f`` px; errors are reported in px of the native scale (divided by ``f``).
With ``--condition`` the live image is rendered under it at its native size (``tralign.datasets.conditions``),
then cut, as a camera's noise would be. Scoring, row files and tables are benchmarks/resolution.py's; per-pair
answers go to ``ROWS/<set>[@<condition>]-<view>-<slug>.json`` (kept, so a run resumes).

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/aspect.py --rows /tmp/aspect-rows --json docs/results/aspect-base.json

16:9 views (``--views 1024x384 683x384 1280x720 1920x1080``; not in the default list): every image cut to its centre
683x384 (columns 170..852, 16:9 at the sets' pixel scale, two thirds of the horizontal view), as ``683x384``, and
that crop resized (``cv2.INTER_LINEAR``) to exactly 1280x720 and 1920x1080, the common HD camera sizes. Their
factor is the horizontal one, 1280 / 683 and 1920 / 683 (1.8741, 2.8111; vertically 1.875 and 2.8125): a shift is
horizontal. ``wide_gt`` counts the pairs with |gt| over half of the 683 px crop (341 px). The default ``fuse`` before
change E (main at 2603ae1):

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/aspect.py --rows /tmp/hd-rows \
        --views 1024x384 683x384 1280x720 1920x1080 --json docs/results/hd-base.json

Change E (written down and committed before the changed code ran on the sets; the diagnosis was known then: clean,
``fuse`` fails 2 / 0 / 4 / 12 Michigan and 7 / 10 / 15 / 14 Stromovka pairs at 1024x384 / 683x384 / 1280x720 /
1920x1080 (docs/results/hd-base.json); ``grief-xfeat:scale=0.5,reference_width=1024`` alone, whose network input is
512x288 at all three 16:9 views, fails 0 / 16 Michigan and 13 / 16 Stromovka pairs at 683x384 / 1920x1080, and 0 and
11 at 1920x1080 with ``max_dy=281.1`` (100 x 2.811); ``grief-star-brief`` 49 -> 33 and 59 -> 60 at 1920x1080 likewise).
Cause: both keypoint members drop matches with ``|dy| >= max_dy`` = 100 px of the image as given, 26 % of the sets'
384 px height but 9 % of 1080 (36 px of the scene at the sets' scale). Fix: the feature config's option
``reference_height`` (none by default: unchanged): ``max_dy`` is in pixels of an image that many px high, the gate
``|dy| < max_dy x height / reference_height`` px of the image as given (a vertical length follows the height; the
vote's ``bin_width`` and ``vote_range`` are horizontal and stay as they are). Not combined with the feature config's
own ``reference_width`` (change C, an option), whose gate is in its reference pixels. ``fuse``'s default members would
become ``grief-star-brief:reference_height=384|grief-xfeat:scale=0.5;reference_width=1024;reference_height=384|
snn-xfeat:window_share=0.375``: 384 is the sets' height, for which GRIEF's 100 px was set, so at 1024x384 (and at
512x384) nothing changes. Kept only if every estimate of ``fuse`` and of its members is the same at 1024x384 on both
sets (pair by pair, ``--identical``) and at 1280x720 and at 1920x1080, clean, ``fuse`` fails no more often than the
current default on both sets and less often on at least one; otherwise E stays an option and the default is
unchanged. No value is chosen on the data. Caveat (as for the crop): the crop keeps the sets' vertical view, so a
height-relative gate is the scene's gate on these views by construction; a camera that keeps the sets' horizontal
view instead would want it relative to the width, which no data here can tell.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/aspect.py --rows /tmp/hd-e-rows --views 1024x384 683x384 1280x720 \
        1920x1080 -m "fuse:members=grief-star-brief|grief-xfeat:scale=0.5;reference_width=1024|\
snn-xfeat:window_share=0.375,mimic=0|1|1,xfeat_runtime=onnx" --label "fuse (before E)" -m fuse --label "fuse" \
        --identical "fuse (before E)" fuse --json docs/results/hd-e.json

(A fresh ``--rows`` folder: rows are keyed by the spec, and ``fuse``'s rows from before E would be read back.)
Measured, kept: identical at 1024x384 (330 and 101 pairs, none differs, members included); at 1280x720 / 1920x1080
``fuse`` fails 0 / 0 Michigan pairs instead of 4 / 12 and 10 / 10 Stromovka pairs instead of 15 / 14 (683x384, 384 px
high, is unchanged: 0 and 10).

Change D (written down and committed before the changed code ran on the sets; the diagnosis was known then: the
default ``fuse``'s Siamese member fails 119 / 120 / 120 of 330 Michigan pairs at 512x384 / 640x480 / 1024x768 and
71 of 101 Stromovka pairs at each, against 23 and 34 on the padded crop and 27 and 12 at 1024x384; ``fuse`` fails
18 / 13 / 14 and 49 / 48 / 48, 9 and 44 padded). Cause: the map window is a square of the 192 px input height, so
a 4:3 image's 256x192 input leaves 32 input px either side (+-64 px of a 512x384 image, 82 Michigan pairs have
|gt| > 64) where an 8:3 one leaves 160 (+-320 of 1024). Fix: the Siamese aligner's option ``window_share`` (none by
default: unchanged), the map window as a share of the input width, and ``fuse``'s default third member would become
``snn-xfeat:window_share=0.375``: 192 / 512, the model's own window at the data sets' 8:3, so at 1024x384 nothing
changes. Kept only if every estimate of ``fuse`` and of its members is the same at 1024x384 on both sets (pair by
pair, ``--identical``) and at each 4:3 view (512x384, 640x480, 1024x768), clean, ``fuse`` fails no more often than
the current default on both sets and less often on at least one; otherwise D stays an option and the default is
unchanged. No value is chosen on the data (0.375 follows from the shipped model's window and the sets' size).

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/aspect.py --rows /tmp/aspect-rows \
        -m fuse --label "fuse" --label "fuse (D)" --identical fuse "fuse (D)" \
        -m "fuse:members=grief-star-brief|grief-xfeat:scale=0.5;reference_width=1024|snn-xfeat:window_share=0.375,\
mimic=0|1|1,xfeat_runtime=onnx" --json docs/results/aspect-d.json
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from common import DATA, machine, need_data
from resolution import SETS, identical_at, slug, stored, summarise

from tralign.datasets import open_dataset
from tralign.datasets.conditions import with_condition
from tralign.evaluation.executors import set_up_evaluation_process
from tralign.methods import make_method

NATIVE = (384, 1024)
CROP = 512  # px: the centre 4:3 crop of a 384 px high image
CROP_HD = 683  # px: the centre 16:9 crop of a 384 px high image (682.7 rounded)
WIDE_GT = {CROP: CROP // 2, CROP_HD: CROP_HD // 2}  # |gt| over this: less than half of the crop is in both images


def crop(img: np.ndarray, width: int = CROP) -> np.ndarray:
    h, w = img.shape[:2]
    if (h, w) != NATIVE:
        raise SystemExit(f"expected {NATIVE[1]}x{NATIVE[0]} images, got {w}x{h}")
    left = (w - width) // 2
    return img[:, left : left + width]


def crop_hd(img: np.ndarray) -> np.ndarray:
    return crop(img, CROP_HD)


def upscaled(factor: float) -> Callable[[np.ndarray], np.ndarray]:
    def view(img: np.ndarray) -> np.ndarray:
        c = crop(img)
        size = (round(c.shape[1] * factor), round(c.shape[0] * factor))
        return cv2.resize(c, size, interpolation=cv2.INTER_LINEAR)

    return view


def resized_hd(width: int, height: int) -> Callable[[np.ndarray], np.ndarray]:
    """The 16:9 crop resized to exactly ``width x height`` (a camera's size, not a rounded product)."""

    def view(img: np.ndarray) -> np.ndarray:
        return cv2.resize(crop_hd(img), (width, height), interpolation=cv2.INTER_LINEAR)

    return view


def padded(img: np.ndarray) -> np.ndarray:
    c = crop(img)
    side = (NATIVE[1] - CROP) // 2
    return cv2.copyMakeBorder(c, 0, 0, side, side, cv2.BORDER_CONSTANT, value=0)


#: view name -> (image -> view, factor of the ground truth and the threshold)
VIEWS: dict[str, tuple[Callable[[np.ndarray], np.ndarray], float]] = {
    "1024x384": (lambda img: img, 1.0),
    "512x384": (crop, 1.0),
    "640x480": (upscaled(1.25), 1.25),
    "1024x768": (upscaled(2.0), 2.0),
    "1024x384pad": (padded, 1.0),
    # 16:9: the horizontal factor is the one that scales a horizontal shift (1280 / 683 = 1.8741, 1920 / 683 =
    # 2.8111; the vertical ones are 1.875 and 2.8125)
    "683x384": (crop_hd, 1.0),
    "1280x720": (resized_hd(1280, 720), 1280 / CROP_HD),
    "1920x1080": (resized_hd(1920, 1080), 1920 / CROP_HD),
}
HD_VIEWS = ("683x384", "1280x720", "1920x1080")


def run_view(spec: str, pairs: list[Any], view: str) -> dict[str, Any]:
    aligner = make_method(spec)
    transform, factor = VIEWS[view]
    prepared: dict[str, Any] = {}

    def prep(ref: Any) -> Any:
        if ref.key not in prepared:
            prepared[ref.key] = aligner.prepare(np.ascontiguousarray(transform(ref.load(color=aligner.color))))
        return prepared[ref.key]

    rows = {}
    for pair in pairs:
        est = aligner.compare(prep(pair.map_image), prep(pair.live_image))
        row: dict[str, Any] = {"shift": est.shift, "reason": est.reason, "gt": pair.gt_shift * factor, "factor": factor}
        if "members" in est.info:
            row["members"] = {s: {"shift": m[0], "reason": m[2]} for s, m in est.info["members"].items()}
        rows[pair.id] = row
    return {"spec": spec, "view": view, "rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--views", nargs="+", default=[v for v in VIEWS if v not in HD_VIEWS], choices=list(VIEWS), help="default: the 4:3 ones"
    )
    parser.add_argument("-m", "--method", action="append", default=None, help="default: fuse")
    parser.add_argument("--label", action="append", default=None, help="a name for each --method in the tables, in order")
    parser.add_argument(
        "--identical",
        nargs=2,
        action="append",
        default=[],
        metavar=("LABEL", "LABEL"),
        help="compare two methods' estimates (and their members', in order) pair by pair at 1024x384",
    )
    parser.add_argument("--sets", nargs="+", default=list(SETS))
    parser.add_argument("--condition", default=None, help="render the live images under it (night, ...)")
    parser.add_argument("--severity", type=float, default=None)
    parser.add_argument("--rows", type=Path, required=True, help="folder of per-pair answers (resumes)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--limit", type=int, default=None)
    args = parser.parse_args()
    methods = args.method or ["fuse"]
    labels = dict(zip(methods, args.label or methods, strict=True))
    need_data(*args.sets)
    set_up_evaluation_process(1)
    args.rows.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "machine": machine(),
        "threshold_native_px": 35.0,
        "views": {v: VIEWS[v][1] for v in args.views},
        "condition": args.condition,
        "severity": args.severity,
        "wide_gt": {},
        "long": [],
    }
    results: dict[tuple[str, str, str], dict[str, Any]] = {}
    for name in args.sets:
        dataset = open_dataset(DATA / name, **SETS[name])
        if args.condition:
            dataset = with_condition(dataset, args.condition, severity=args.severity)
        pairs = [p for p in dataset.pairs if p.gt_shift is not None][: args.limit]
        tag = name + (f"@{args.condition}-s{args.severity:g}" if args.condition else "")
        report["wide_gt"][name] = {"pairs": len(pairs)}
        for width, wide in WIDE_GT.items():
            if any((v in HD_VIEWS) == (width == CROP_HD) for v in args.views if v != "1024x384"):
                report["wide_gt"][name][f"abs_gt_over_{wide}"] = sum(abs(p.gt_shift) > wide for p in pairs)
        for view in args.views:
            for spec in methods:
                path = args.rows / f"{tag}-{view}-{slug(spec)}.json"
                result = stored(path, partial(run_view, spec, pairs, view))
                result["spec"] = labels[spec]
                results[name, view, labels[spec]] = result
                for method, numbers in summarise(result).items():
                    report["long"].append({"set": name, "view": view, "method": method, **numbers})
                    print(
                        f"{name:>9} {view:>11} {method:<60} fail {numbers['fails']:>3}/{numbers['n']} "
                        f"median {numbers['median_px']} px",
                        flush=True,
                    )
    report["identical_at_native"] = identical_at(results, args.sets, "1024x384", args.identical)
    for entry in report["identical_at_native"]:
        print(f"{entry['set']:>9} 1024x384 {entry['methods']}: {entry['pairs']} pairs, {len(entry['differ'])} differ")
    report["machine"]["load_average_after"] = machine()["load_average"]
    report["methods"] = {label: spec for spec, label in labels.items()}
    report["rows"] = wide_by_view(report["long"])
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


def wide_by_view(long: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per set and method: failures and median error (native px) per view."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for entry in long:
        row = rows.setdefault((entry["set"], entry["method"]), {"set": entry["set"], "method": entry["method"]})
        row["pairs"] = entry["n"]
        v = entry["view"]
        row[f"fails_{v}"], row[f"median_px_{v}"] = entry["fails"], entry["median_px"]
    return list(rows.values())


if __name__ == "__main__":
    main()
