"""Shared pieces of the speed benchmarks: machine description, timing, tables, JSON.

Every benchmark pins one thread per process, interleaves the variants it compares (so a
load spike hits both), reports medians of >= 3 samples and ratios measured in the same run,
and records the machine (CPU, cores, load average before and after) next to its numbers.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from tralign.datasets.public import data_root

# $TRALIGN_DATA, else ../shared/data beside the repository, else where `tralign data get` puts the sets (as the tests)
DATA = data_root(shared=Path(__file__).resolve().parents[1].parent / "shared" / "data")


def need_data(*names: str) -> None:
    """Stop with what to do when a full data set the benchmark reads is not under DATA (a fresh clone has none)."""
    for name in names:
        if not (DATA / name).is_dir():
            raise SystemExit(
                f"missing data set {DATA / name}: get it with `tralign data get {name}`, "
                "or set TRALIGN_DATA to the folder that holds it"
            )


def machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from importlib import metadata

    versions = {}
    for name in ("numpy", "opencv-contrib-python-headless", "dask", "distributed"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "versions": versions,
        "host": platform.node(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    value = fn()
    return value, (time.perf_counter() - start) * 1000


def median(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.2f}" if isinstance(v, float) else str(v)

    widths = [max(len(c), *(len(fmt(r.get(c, ""))) for r in rows)) for c in columns]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=False))]
    lines += ["  ".join(fmt(r.get(c, "")).ljust(w) for c, w in zip(columns, widths, strict=False)) for r in rows]
    return "\n".join(lines)


def finish(name: str, result: dict[str, Any], json_path: str | Path | None, started: dict[str, Any]) -> dict[str, Any]:
    result = {"benchmark": name, "machine": started, **result}
    result["machine"]["load_average_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(result, indent=2, default=float) + "\n")
    return result


def pin() -> None:
    from tralign.evaluation.runner import pin_threads

    pin_threads(1)


def need_folder(folder: str | Path, what: str = "run folder") -> Path:
    """``folder``, or a stop naming it and where it comes from: the screens read run folders under /work/runs
    that a fresh clone does not have, and each screen's docstring lists the commands that make them."""
    if not Path(folder).exists():
        script = Path(sys.argv[0]).name or "this script"
        how = "get it with `tralign data get`, see" if what == "data set" else "make it with the commands in"
        raise SystemExit(f"missing {what} {folder}: {how} the docstring of benchmarks/{script}")
    return Path(folder)


def named_folders(items: list[str], what: str = "run folder") -> dict[str, Path]:
    """``NAME=FOLDER`` arguments as name -> folder, each checked to exist (:func:`need_folder`)."""
    folders = {}
    for item in items:
        name, sep, folder = item.partition("=")
        if not (sep and name and folder):
            raise SystemExit(f"{item!r}: expected NAME=FOLDER")
        folders[name] = need_folder(folder, what)
    return folders


def run_folders(items: list[str], runs: int | None = None) -> dict[str, list[str]]:
    """The screens' ``NAME=RUN[,RUN...]`` arguments as data set name -> its run folders, in order; with ``runs``,
    each set must name that many. Every folder is checked to exist (:func:`need_folder`)."""
    folders = {}
    for item in items:
        name, sep, listed = item.partition("=")
        if not (sep and name and listed):
            raise SystemExit(f"{item!r}: expected NAME=RUN[,RUN...]")
        folders[name] = listed.split(",")
        if runs is not None and len(folders[name]) != runs:
            raise SystemExit(f"{item!r}: expected {runs} run folders after {name}=, got {len(folders[name])}")
        for folder in folders[name]:
            need_folder(folder)
    return folders


def no_estimate(shift: Any) -> bool:
    """Whether ``shift`` (straight from an aligner's ``compare``) is no answer: None, NaN, infinite or not a number.
    The package turns such a shift into "no estimate" (``tralign.types.finite_estimate``) before it scores or steers;
    a screen reading ``est.shift`` itself must too, or ``|NaN - gt| > t`` is False and the NaN counts as a success."""
    return not (isinstance(shift, numbers.Real) and math.isfinite(shift))


def error_or_inf(shift: Any, gt: Any) -> float:
    """``|shift - gt|`` px, or infinity for no estimate (:func:`no_estimate`), so that ``error > t`` and medians
    count it as the failure it is (a NaN shift gave a NaN error that ``> t`` passed over). A pair without ground
    truth cannot be scored: a ValueError, not the success that ``|shift - NaN| > t`` made of it."""
    if no_estimate(gt):
        raise ValueError(f"a pair without ground truth (gt={gt!r}) cannot be scored")
    return math.inf if no_estimate(shift) else abs(float(shift) - float(gt))


def is_failure(shift: Any, gt: Any, threshold: float = 35.0) -> bool:
    """A pair's failure as ``tralign summary`` counts it (``tralign.evaluation.stats.failures``): no estimate
    (:func:`no_estimate`) or ``|shift - gt| > threshold`` px (:func:`error_or_inf`)."""
    return error_or_inf(shift, gt) > threshold


def run_failures(run: str | Path, method: str, threshold: float = 35.0) -> dict[str, bool]:
    """pair id -> failed (no estimate or |error| > ``threshold`` px) of ``method`` in a run folder, over the pairs
    ``tralign summary`` scores (``tralign.evaluation.stats.failures``): an input error is not an attempt, and a pair
    without ground truth cannot be scored (``|estimate - NaN| > threshold`` is False: it counted as a success)."""
    from tralign.evaluation.stats import failures, scored
    from tralign.evaluation.store import load_results

    frame = load_results(run)
    frame = scored(frame[frame["method"] == method])
    return dict(zip(frame["pair_id"], failures(frame, threshold).tolist(), strict=True))


def run_cell(pair_id: str) -> str:
    """The robustness cell a run folder's pair id names: ``glare-s0.3`` for ``<id>@glare-s0.3``, ``glare`` (the
    default severity, 0.6) for ``<id>@glare``, ``clean`` for a plain id."""
    return pair_id.split("@", 1)[1] if "@" in pair_id else "clean"
