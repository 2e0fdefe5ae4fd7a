"""Replay a field run: align every repeat frame against the taught frame at the same distance.

What a BearNav user checks after a run: the shift ``x_live - x_map`` (px) over the distance
travelled, where the method found no estimate, and whether it kept up with the camera. Every
frame of the image topic is used (the bag's frame rate); the taught frame is the one whose
odometry distance is nearest (as BearNav's map preprocessor picks it). Both bags need
``nav_msgs/Odometry`` (distance = path length of its positions, see ``tralign.datasets.rosbag``).
The frames of both bags are held in memory: for long runs, import them with
``tralign import-bag --every 0.1m`` first and align the resulting folders instead.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tralign.api import Map, Place, PreparedMap, load_method
from tralign.errors import DataError
from tralign.nav.controller import ControllerConfig, RepeatController, TaughtProfile

if TYPE_CHECKING:
    from tralign.datasets.rosbag import Frame

NO_ODOMETRY = "no nav_msgs/Odometry in this bag: replay pairs frames by distance"


def _distance(frame: Frame, bag: str | Path) -> float:
    """The frame's odometry distance. read_frames gives every frame of a bag one, or none
    (no odometry), so past the check of the first frame this never raises."""
    if frame.distance_m is None:
        raise DataError(NO_ODOMETRY, path=bag)
    return frame.distance_m


def replay(
    teach_bag: str | Path,
    repeat_bag: str | Path,
    topic: str,
    method: str,
    repeat_topic: str | None = None,
    odom_topic: str | None = None,
    profile: TaughtProfile | None = None,
    config: ControllerConfig | None = None,
    image_bits: int = 16,
) -> tuple[Any, dict[str, Any]]:
    """Per repeat frame: time, stamp, distance, taught frame's distance, shift, confidence, latency.

    ``image_bits``: the significant bits of 16-bit frames (12 for a 12-bit camera's 0..4095), as for
    ``tralign import-bag --image-bits``.

    With a taught ``profile`` also the command the repeat controller gives for the frame
    (``forward``, ``angular``: :meth:`RepeatController.command` with ``config``), i.e. what
    ``tralign ros2 repeat`` publishes for it. Returns ``(frame table, summary)``.
    """
    import pandas as pd

    from tralign.datasets.rosbag import read_frames

    teach, teach_info = read_frames(teach_bag, topic, odom_topic=odom_topic, image_bits=image_bits)
    repeat, repeat_info = read_frames(repeat_bag, repeat_topic or topic, odom_topic=odom_topic, image_bits=image_bits)
    for frames, bag in ((teach, teach_bag), (repeat, repeat_bag)):
        if not frames:
            raise DataError("no image frames on the topic", path=bag)
        if frames[0].distance_m is None:
            raise DataError(NO_ODOMETRY, path=bag)
    map_ = Map([Place(_distance(f, teach_bag), image=f.image) for f in teach])
    aligner = load_method(method)
    law = None if profile is None else RepeatController(aligner, map_, profile, config or ControllerConfig())
    prepared: dict[int, PreparedMap] = {}
    rows = []
    for f in repeat:
        distance = _distance(f, repeat_bag)
        place = map_.at(distance)
        if place.index not in prepared:
            prepared[place.index] = aligner.prepare_map(place.load(color=aligner.method.color))
        aligner.use_map(prepared[place.index])
        start = time.perf_counter()
        try:
            est = aligner.align(f.image)
        except DataError as err:
            raise DataError(f"repeat frame at {distance:.2f} m: {err}", path=repeat_bag) from None
        latency_ms = (time.perf_counter() - start) * 1000
        rows.append(
            {
                "time_s": (f.bag_time_ns - repeat[0].bag_time_ns) / 1e9,
                "stamp_ns": f.stamp_ns,
                "distance_m": distance,
                "teach_distance_m": place.distance,
                "shift_px": est.shift,
                "confidence": est.confidence,
                "n_inliers": est.n_inliers,
                "reason": est.reason,
                "latency_ms": latency_ms,
                **({} if law is None else dict(zip(("forward", "angular"), law.command(est, distance)[:2], strict=True))),
            }
        )
    table = pd.DataFrame(rows)
    period_ms = float(np.median(np.diff(table["time_s"])) * 1000) if len(table) > 1 else float("nan")
    shifts = table["shift_px"].dropna().astype(float)
    summary = {
        "method": method,
        "teach_bag": str(teach_bag),
        "repeat_bag": str(repeat_bag),
        "topic": topic,
        "teach_frames": len(teach),
        "repeat_frames": len(repeat),
        "skipped_frames": len(teach_info["problems"]) + len(repeat_info["problems"]),
        "found_share": float(table["shift_px"].notna().mean()),
        "median_abs_shift_px": float(shifts.abs().median()) if len(shifts) else None,
        "max_abs_shift_px": float(shifts.abs().max()) if len(shifts) else None,
        "median_latency_ms": float(table["latency_ms"].median()),
        "p95_latency_ms": float(table["latency_ms"].quantile(0.95)),
        "frame_period_ms": period_ms,
        "keeps_up": bool(table["latency_ms"].quantile(0.95) < period_ms) if len(table) > 1 else None,
    }
    from tralign.nav.simulate_results import plain_json

    return table, plain_json(summary)


def plot_shift(table: Any, path: Path, title: str = "") -> None:
    """Shift over distance; frames without an estimate are marked at the bottom."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3))
    found = table["shift_px"].notna()
    ax.plot(table.loc[found, "distance_m"], table.loc[found, "shift_px"].astype(float), ".-", ms=3, lw=0.8, label="shift")
    if (~found).any():
        lo = float(table.loc[found, "shift_px"].min()) if found.any() else 0.0
        ax.plot(table.loc[~found, "distance_m"], np.full((~found).sum(), lo), "rx", ms=4, label="no estimate")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("distance (m)")
    ax.set_ylabel("x_live - x_map (px)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_replay(out: Path, table: Any, summary: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "replay.csv", index=False)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    plot_shift(
        table, out / "shift.png", f"{summary['method']}: {Path(summary['repeat_bag']).name} vs {Path(summary['teach_bag']).name}"
    )
