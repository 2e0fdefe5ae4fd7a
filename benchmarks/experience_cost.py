"""Cost per live frame of aligning with a place's experiences (``multi``) against the single pair.

A robot prepares its map place ahead (the taught image, its experiences, its neighbours); a
live frame then costs its own preparation, one comparison per view and the fusion. This
measures exactly that on real Michigan images (place 1: session 01 taught, sessions 02..N as
experiences, session 12 live), one thread, the variants interleaved frame by frame, medians
of ``--repeat`` frames each and the ratio to the single pair measured in the same run.

    python benchmarks/experience_cost.py --method fuse --views 1,3,6,11 --json docs/results/bench-experience-cost.json

``--select 2`` adds ``multi:...,select=2`` on the largest place: the live frame's thumbnail, the
ranking of the experiences and the comparisons with the taught view and the 2 chosen ones.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import DATA, finish, machine, median, need_data, table


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--method", default="fuse")
    parser.add_argument("--views", default="1,3,6,11", help="views per place (1 = the taught image alone)")
    parser.add_argument("--select", default="", help="also multi with select=M on the largest place (comma-separated M)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    need_data("michigan")
    started = machine()

    from tralign.evaluation.executors import pin_threads
    from tralign.images import load_image
    from tralign.methods import make_method
    from tralign.methods.experience import ExperienceAligner, Thumbed, View, Views
    from tralign.methods.similarity import thumbnail

    pin_threads(1)
    single = make_method(args.method)
    multi = ExperienceAligner(inner=single)
    counts = [int(v) for v in args.views.split(",")]
    paths = [DATA / "michigan" / "images" / f"{s:02d}01.jpg" for s in range(1, 13)]
    images = [load_image(p, color=single.color) for p in paths]
    live_img = images[-1]
    prepared = [single.prepare(img) for img in images[: max(counts)]]
    places = {
        n: Views(tuple(View(p, 0.0, 1.0, "experience" if i else "taught", str(i)) for i, p in enumerate(prepared[:n])))
        for n in counts
    }

    variants: dict[str, tuple[ExperienceAligner, Views]] = {f"multi, {n} views": (multi, places[n]) for n in counts}
    top = max(counts)
    for m in [int(v) for v in args.select.split(",") if v]:
        thumbed = Views(
            tuple(
                dataclasses.replace(v, prepared=Thumbed(v.prepared, thumbnail(images[i])))
                for i, v in enumerate(places[top].views)
            )
        )
        variants[f"multi, {top} views, select={m}"] = (ExperienceAligner(inner=single, select=m), thumbed)
    samples: dict[str, list[tuple[float, float]]] = {"single pair": []} | {name: [] for name in variants}
    single.compare(prepared[0], single.prepare(live_img))  # warm-up: lazy model loading is not a frame's cost
    for _ in range(args.repeat):  # interleaved: a load spike hits every variant
        for name in samples:
            start, cpu = time.perf_counter(), time.thread_time()
            if name == "single pair":
                single.compare(prepared[0], single.prepare(live_img))
            else:
                aligner, place = variants[name]
                aligner.compare(place, aligner.prepare(live_img))
            samples[name].append(((time.perf_counter() - start) * 1000, (time.thread_time() - cpu) * 1000))
    base = median([ms for ms, _ in samples["single pair"]])
    rows = []
    for name, values in samples.items():
        wall = median([ms for ms, _ in values])
        rows.append(
            {
                "variant": name,
                "views": 1 if name == "single pair" else int(name.split(", ")[1].split()[0]),
                "ms_per_frame": wall,
                "cpu_ms_per_frame": median([c for _, c in values]),
                "ratio_to_single": wall / base,
                "frames": len(values),
            }
        )
    print(table(rows, ["variant", "views", "ms_per_frame", "cpu_ms_per_frame", "ratio_to_single", "frames"]))
    command = "python benchmarks/experience_cost.py " + " ".join(argv if argv is not None else sys.argv[1:])
    return finish("experience-cost", {"method": args.method, "command": command, "rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
