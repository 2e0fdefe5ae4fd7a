"""Cost per live frame of aligning with a place's experiences (``multi``) against the single pair.

A robot prepares its map place ahead (the taught image, its experiences, its neighbours); a
live frame then costs its own preparation, one comparison per view and the fusion. This
measures exactly that on real Michigan images (place 1: session 01 taught, sessions 02..N as
experiences, session 12 live), one thread, the variants interleaved frame by frame, medians
of ``--repeat`` frames each and the ratio to the single pair measured in the same run.

    python benchmarks/experience_cost.py --method fuse --views 1,3,6,11 --json docs/results/bench-experience-cost.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import DATA, finish, machine, median, table


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--method", default="fuse")
    parser.add_argument("--views", default="1,3,6,11", help="views per place (1 = the taught image alone)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    started = machine()

    from tralign.evaluation.executors import pin_threads
    from tralign.images import load_image
    from tralign.methods import make_method
    from tralign.methods.experience import ExperienceAligner, View, Views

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

    samples: dict[str, list[tuple[float, float]]] = {"single pair": []} | {f"multi, {n} views": [] for n in counts}
    single.compare(prepared[0], single.prepare(live_img))  # warm-up: lazy model loading is not a frame's cost
    for _ in range(args.repeat):  # interleaved: a load spike hits every variant
        for name in samples:
            start, cpu = time.perf_counter(), time.thread_time()
            live = single.prepare(live_img)
            if name == "single pair":
                single.compare(prepared[0], live)
            else:
                multi.compare(places[int(name.split(", ")[1].split()[0])], live)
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
