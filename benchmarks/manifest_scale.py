"""How long ``tralign validate`` takes on a big manifest (issue 11, item 12).

Usage: python benchmarks/manifest_scale.py [--rows 20000,1000000] [--images 1000] [--repeat 1] [--json out.json]
       python benchmarks/manifest_scale.py --duplicates 20000

``--duplicates N`` instead times the refusal of a manifest listing N ids twice each (2N
rows): the case whose check was quadratic before issue 11.

Writes, per size, a CSV manifest of ROWS pairs over IMAGES distinct small PNG files
(every id unique, every image used by many rows, as in a long traversal against one map)
and times (wall clock, and the CPU time of validate), in this one process, loading it (``open_dataset``: parsing, path checks,
duplicate-id check) and the whole ``validate`` check (``validate_dataset``: loading plus
decoding every distinct image once). Prints the median seconds of each; the machine's
load makes absolute numbers drift, so compare sizes measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

from tralign.cli.validate import validate_dataset
from tralign.datasets import open_dataset


def write_manifest(folder: Path, rows: int, images: int) -> Path:
    (folder / "img").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(images):
        cv2.imwrite(str(folder / "img" / f"{i:06d}.png"), rng.integers(0, 255, (24, 32), np.uint8))
    path = folder / f"m{rows}.csv"
    with path.open("w") as f:
        f.write("id,map,live,gt,condition,sequence,position,tags\n")
        for r in range(rows):
            place, traversal = r % images, r // images
            f.write(
                f"t{traversal}/p{place},img/{place:06d}.png,img/{(place + 1) % images:06d}.png,"
                f"{r % 7 - 3},day,t{traversal},{place},\n"
            )
    return path


def time_duplicates(rows: int, images: int) -> None:
    from tralign.errors import DataError

    with tempfile.TemporaryDirectory() as tmp:
        path = write_manifest(Path(tmp), rows, images)
        lines = path.read_text().splitlines()
        path.write_text("\n".join(lines + lines[1:]) + "\n")
        cpu = time.process_time()
        try:
            open_dataset(path)
        except DataError as err:
            print(str(err)[:100])
        print(f"{2 * rows} rows, {rows} ids listed twice: refused after {time.process_time() - cpu:.2f} s CPU")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="20000,1000000")
    parser.add_argument("--images", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--duplicates", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    if args.duplicates:
        time_duplicates(args.duplicates, args.images)
        return
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for rows in (int(r) for r in args.rows.split(",")):
            path = write_manifest(Path(tmp), rows, args.images)
            load_s, validate_s, validate_cpu_s = [], [], []
            for _ in range(args.repeat):
                start = time.perf_counter()
                ds = open_dataset(path)
                load_s.append(time.perf_counter() - start)
                del ds
                start, cpu = time.perf_counter(), time.process_time()
                report = validate_dataset(open_dataset(path))
                validate_s.append(time.perf_counter() - start)
                validate_cpu_s.append(time.process_time() - cpu)
                assert len(report.dataset) == rows and report.ok, report.errors[:3]
                del report
            row = {
                "rows": rows,
                "images": args.images,
                "load_s": statistics.median(load_s),
                "validate_s": statistics.median(validate_s),
                "validate_cpu_s": statistics.median(validate_cpu_s),
            }
            results.append(row)
            print(
                f"{rows:>9} rows: load {row['load_s']:.2f} s, validate {row['validate_s']:.2f} s wall, "
                f"{row['validate_cpu_s']:.2f} s CPU (median of {args.repeat})",
                flush=True,
            )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
