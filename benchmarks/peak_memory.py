"""Peak resident memory of one ``fuse`` pair at each of benchmarks/aspect.py's views, one fresh process per view.

Each child process builds the method, aligns the first Stromovka pair as given (1024x384: the models are loaded
then, lazily), then prepares that pair's map and live image at the view (``aspect.VIEWS``: the 16:9 crop resized to
1920x1080, ...) and compares them; it reports ``ru_maxrss`` (``resource.getrusage``, KiB on Linux: the process's
high-water mark) after the warm-up and after the view's pair, so the difference is what the larger images add to a
process that already holds Python, torch, onnxruntime and the models. A child runs under ``RLIMIT_AS`` (``--limit-gib``)
so a runaway allocation stops with a MemoryError instead of filling the machine.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/peak_memory.py --views 1024x384 1280x720 1920x1080 \\
        --json docs/results/hd-memory.json
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
from pathlib import Path
from typing import Any

from common import DATA, machine, need_data


def child(spec: str, view: str, limit_gib: float) -> dict[str, Any]:
    limit = int(limit_gib * 2**30)
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    import numpy as np
    from aspect import VIEWS
    from resolution import SETS

    from tralign.datasets import open_dataset
    from tralign.evaluation.executors import set_up_evaluation_process
    from tralign.methods import make_method

    set_up_evaluation_process(1)
    aligner = make_method(spec)
    transform, factor = VIEWS[view]
    pair = next(p for p in open_dataset(DATA / "stromovka", **SETS["stromovka"]).pairs if p.gt_shift is not None)
    aligner.compare(*(aligner.prepare(ref.load(color=aligner.color)) for ref in (pair.map_image, pair.live_image)))
    built = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    images = [np.ascontiguousarray(transform(ref.load(color=aligner.color))) for ref in (pair.map_image, pair.live_image)]
    est = aligner.compare(aligner.prepare(images[0]), aligner.prepare(images[1]))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "view": view,
        "method": spec,
        "image": f"{images[0].shape[1]}x{images[0].shape[0]}",
        "pair": pair.id,
        "shift": est.shift,
        "gt": pair.gt_shift * factor,
        "maxrss_warm_mib": round(built / 1024, 1),
        "maxrss_after_pair_mib": round(peak / 1024, 1),
        "view_pair_adds_mib": round((peak - built) / 1024, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", nargs="+", default=["1024x384", "1280x720", "1920x1080"])
    parser.add_argument("-m", "--method", default="fuse")
    parser.add_argument("--limit-gib", type=float, default=12.0, help="RLIMIT_AS of each child process")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--child", nargs=2, metavar=("METHOD", "VIEW"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1], args.limit_gib)))
        return
    need_data("stromovka")
    report: dict[str, Any] = {"machine": machine(), "limit_gib": args.limit_gib, "rows": []}
    for view in args.views:
        out = subprocess.run(
            [sys.executable, __file__, "--child", args.method, view, "--limit-gib", str(args.limit_gib)],
            capture_output=True,
            text=True,
            check=False,
        )
        if out.returncode != 0:
            raise SystemExit(f"{view}: the child process failed ({out.returncode}):\n{out.stderr[-2000:]}")
        row = json.loads(out.stdout.strip().splitlines()[-1])
        report["rows"].append(row)
        print(row, flush=True)
    report["machine"]["load_average_after"] = machine()["load_average"]
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
