"""Cost of the heat-map generators per image, one thread, medians over real images.

    python benchmarks/heatmaps_speed.py [N_IMAGES]

Times the sky detector (default 512-px working width, and full size) and Selective Search
(``fast`` at 256 px, the default, and 512 px) on the same images in the same run, so the
ratios are comparable even on a loaded machine; the absolute numbers are not.
"""

from __future__ import annotations

import argparse
import glob
import statistics
import time
from pathlib import Path

import cv2

from tralign.datasets.public import data_root
from tralign.heatmaps.selective_search import SelectiveSearchConfig, selective_search_boxes
from tralign.heatmaps.sky import SkyConfig, detect_sky
from tralign.images import load_image

cv2.setNumThreads(1)


def median_ms(fn, images) -> float:
    times = []
    for img in images:
        start = time.perf_counter()
        fn(img)
        times.append((time.perf_counter() - start) * 1000)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("n", nargs="?", type=int, default=10, metavar="N_IMAGES", help="images, half of each set (default 10)")
    n = parser.parse_args(argv).n
    if n < 2:
        parser.error("N_IMAGES must be at least 2 (one image of each set)")
    # $TRALIGN_DATA, else ../shared/data beside the repository, else where `tralign data get` puts the sets
    data = data_root(shared=Path(__file__).resolve().parents[1].parent / "shared" / "data")
    files = sorted(glob.glob(f"{data}/stromovka/season_0*/*.jpg"))[:: 202 // max(n // 2, 1)][: n // 2]
    files += sorted(glob.glob(f"{data}/michigan/images/*.jpg"))[:: 60 // max(n // 2, 1)][: n // 2]
    if not files:
        raise SystemExit(f"no Stromovka or Michigan images under {data}: get them with `tralign data get` or set TRALIGN_DATA")
    gray = [load_image(f) for f in files]
    rows = {
        "sky, gray, work_width=512 (default)": median_ms(lambda im: detect_sky(im), gray),
        "sky, gray, full size": median_ms(lambda im: detect_sky(im, SkyConfig(work_width=None)), gray),
        "selective search fast, width=256 (default)": median_ms(
            lambda im: selective_search_boxes(im, SelectiveSearchConfig()), gray
        ),
        "selective search fast, width=512": median_ms(
            lambda im: selective_search_boxes(im, SelectiveSearchConfig(width=512)), gray
        ),
    }
    base = rows["sky, gray, work_width=512 (default)"]
    print(f"{len(gray)} images ({gray[0].shape[1]}x{gray[0].shape[0]}), one thread")
    for name, ms in rows.items():
        print(f"{name:45s} {ms:8.1f} ms/image  ({ms / base:5.1f} x default sky)")


if __name__ == "__main__":
    main()
