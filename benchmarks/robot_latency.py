"""Per-frame latency of every preset in a robot's loop: map prepared once, one live frame at a time.

Usage: python benchmarks/robot_latency.py [--methods star-brief,fuse,fuse@2,...] [--frames 40] [--json out.json]

The bundled real sample (Stromovka summer = map, winter = live) is resized to 768x480 (the
thesis's camera size; the aspect ratio changes, which does not matter for timing). Each
method's map images are prepared once outside the timing (``Aligner.prepare_map``); the timed
part is ``Aligner.align(live)``: the live frame's preparation, the comparison and the input
checks. The methods are **interleaved per frame** (frame k of every method, in an order that
rotates from frame to frame, then frame k + 1), so that a change in the machine's load hits
them alike. One thread for OpenCV, torch and BLAS; ``METHOD@N`` is
``load_method(METHOD, threads=N)``: the method may use N threads of its own for one frame
(``fuse``'s stages); ``METHOD#WxH`` runs it on frames resized to ``W x H`` instead (``fuse#640x240``: the same
method at another camera size, timed in the same run). Printed: median and p95 ms per frame of wall-clock time and of the
process's CPU time (on a machine shared with other work the wall time includes waiting for a
core), and the ratios to the reference method measured in the same run (:data:`RATIOS`: wall
median and p95 over its median, p95 over its p95, and the same for CPU time). For ``fuse`` with
a cascade, ``stopped_early`` is the share of frames answered after its first stage. The JSON
keeps ``uptime``'s line before and after the run (the machine's load).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

from tralign.api import load_method
from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.runner import pin_threads
from tralign.methods import METHODS

SIZE = (768, 480)  # width, height


def frames(color: bool, size: tuple[int, int] = SIZE) -> list[tuple[np.ndarray, np.ndarray]]:
    pairs = []
    for pair in open_dataset(sample_path()).pairs:
        map_img, live_img = pair.load(color=color)
        pairs.append(
            (cv2.resize(map_img, size, interpolation=cv2.INTER_AREA), cv2.resize(live_img, size, interpolation=cv2.INTER_AREA))
        )
    return pairs


def frame_size(text: str) -> tuple[int, int]:
    """``"640x240"`` -> ``(640, 240)``; a clear error for anything else."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"frame size {text!r}: expected WIDTHxHEIGHT, e.g. 640x240") from None
    if width < 32 or height < 32:
        raise SystemExit(f"frame size {text!r}: both sides must be at least 32 px")
    return width, height


class Subject:
    """One method (``SPEC``, ``SPEC@THREADS``, either with ``#WxH``), its maps prepared, its frames timed."""

    def __init__(self, name: str):
        method, _, size = name.partition("#")
        spec, _, threads = method.partition("@")
        self.name = name
        self.aligner = load_method(spec, threads=int(threads) if threads else None)
        self.pairs = frames(self.aligner.method.color, frame_size(size) if size else SIZE)
        self.maps = [self.aligner.prepare_map(m) for m, _ in self.pairs]
        self.aligner.use_map(self.maps[0])
        self.aligner.align(self.pairs[0][1])  # warm-up: lazy initialisation, model loading
        self.wall: list[float] = []
        self.cpu: list[float] = []
        self.stages: list[int] = []

    def frame(self, k: int) -> None:
        i = k % len(self.pairs)
        self.aligner.use_map(self.maps[i])  # not timed: a robot prepares each map place once
        start, start_cpu = time.perf_counter(), time.process_time()
        est = self.aligner.align(self.pairs[i][1])
        self.cpu.append((time.process_time() - start_cpu) * 1000)
        self.wall.append((time.perf_counter() - start) * 1000)
        if "cascade" in est.info:
            self.stages.append(int(est.info["cascade"]["stage"]))

    def result(self) -> dict[str, float]:
        out = {
            "median_ms": float(np.median(self.wall)),
            "p95_ms": float(np.percentile(self.wall, 95)),
            "cpu_median_ms": float(np.median(self.cpu)),
            "cpu_p95_ms": float(np.percentile(self.cpu, 95)),
            "frames": len(self.wall),
        }
        if self.stages:
            out["stopped_early"] = float(np.mean(np.array(self.stages) == 1))
        return out


#: each method's wall median and p95 over the reference's median, its p95 over the reference's p95, and
#: the same for CPU time (the frame's own cost, apart from waiting for a core on a shared machine)
RATIOS = (
    "ratio_to_reference",
    "p95_ratio_to_reference",
    "p95_ratio_to_reference_p95",
    "cpu_ratio_to_reference",
    "cpu_p95_ratio_to_reference_p95",
)


def add_ratios(r: dict, ref: dict | None) -> None:
    """The ratios of one method's result ``r`` to the reference method's result ``ref`` (same run)."""
    pairs = {
        "ratio_to_reference": ("median_ms", "median_ms"),
        "p95_ratio_to_reference": ("p95_ms", "median_ms"),
        "p95_ratio_to_reference_p95": ("p95_ms", "p95_ms"),
        "cpu_ratio_to_reference": ("cpu_median_ms", "cpu_median_ms"),
        "cpu_p95_ratio_to_reference_p95": ("cpu_p95_ms", "cpu_p95_ms"),
    }
    for key, (mine, theirs) in pairs.items():
        r[key] = r[mine] / ref[theirs] if ref and ref.get(theirs) else None


def rows_of(results: dict) -> list[dict]:
    """The rows as the other benchmarks write them, for the docs' bench-table marker."""
    keys = ("median_ms", "p95_ms", "cpu_median_ms", "cpu_p95_ms", *RATIOS)
    return [
        {"method": spec, **{k: r.get(k) for k in keys}, "stopped_early": r.get("stopped_early"), "error": r.get("error", "")}
        for spec, r in results.items()
    ]


def uptime() -> str:
    """``uptime``'s line (load averages over 1, 5, 15 min): the machine is shared, the times depend on it."""
    import subprocess

    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False, timeout=10).stdout.strip()
    except OSError:
        return f"load average: {', '.join(f'{x:.2f}' for x in os.getloadavg())}"


def run(names: list[str], n_frames: int) -> dict[str, dict[str, float | str]]:
    subjects, results = [], {}
    for name in names:
        try:
            subjects.append(Subject(name))
        except Exception as err:  # a method whose optional dependency is missing is reported, not fatal
            results[name] = {"error": f"{type(err).__name__}: {err}"}
    for k in range(n_frames):
        shift = k % max(len(subjects), 1)
        for subject in subjects[shift:] + subjects[:shift]:  # the order rotates: no method always runs first
            subject.frame(k)
    for subject in subjects:
        results[subject.name] = subject.result()
    return {name: results[name] for name in names}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", default=",".join(METHODS.names()))
    parser.add_argument("--reference", default="star-brief")
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--json")
    args = parser.parse_args()
    pin_threads(1)
    started_load, started_uptime = list(os.getloadavg()), uptime()
    results = run(args.methods.split(","), args.frames)
    ref = results.get(args.reference, {}).get("median_ms")
    print(
        f"{'method':28s} {'median ms':>10s} {'p95 ms':>8s} {'cpu median':>11s} {'cpu p95':>8s} "
        f"{'median x ref':>13s} {'p95 x ref':>10s} {'early':>6s}"
    )
    for spec, r in results.items():
        if "error" in r:
            print(f"{spec:28s} {r['error']}")
            continue
        add_ratios(r, results[args.reference] if ref else None)
        ratio = f"{r['ratio_to_reference']:.2f}" if ref else "-"
        p95_ratio = f"{r['p95_ratio_to_reference']:.2f}" if ref else "-"
        early = f"{r['stopped_early']:.2f}" if "stopped_early" in r else ""
        print(
            f"{spec:28s} {r['median_ms']:10.1f} {r['p95_ms']:8.1f} {r['cpu_median_ms']:11.1f} {r['cpu_p95_ms']:8.1f} "
            f"{ratio:>13s} {p95_ratio:>10s} {early:>6s}"
        )
    ended_uptime = uptime()
    print(f"uptime before: {started_uptime}\nuptime after:  {ended_uptime}")
    if args.json:
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from common import machine

        rows = rows_of(results)
        described = machine()
        described["load_average_after"] = list(os.getloadavg())
        described["load_average"] = started_load
        described["uptime_before"] = started_uptime  # the machine's load, as `uptime` says
        described["uptime_after"] = ended_uptime
        meta = {
            "command": "python benchmarks/robot_latency.py "
            + " ".join(f"--{k} {v}" for k, v in vars(args).items() if v and k != "json"),
            "size": f"{SIZE[0]}x{SIZE[1]} (METHOD#WxH: W x H)",
            "threads": 1,
            "interleaved": "per frame",
            "cpu": platform.processor() or platform.machine(),
            "cv2": cv2.__version__,
            "reference": args.reference,
        }
        with open(args.json, "w") as f:
            json.dump(
                {"benchmark": "robot-latency", "meta": meta, "results": results, "rows": rows, "machine": described}, f, indent=2
            )


if __name__ == "__main__":
    main()
