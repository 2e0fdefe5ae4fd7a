"""What a ``tralign simulate`` run leaves behind: the summary per method and condition, the run
folder's files (frames.parquet, runs.csv, summary.json), its two figures and a Markdown section.

The closed-loop model itself is in :mod:`tralign.nav.simulate`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from tralign.nav.simulate import SimConfig, TaughtPath, turning_profile


def plain_json(value: Any) -> Any:
    """``value`` with every NaN or infinite float as None (nested dicts and lists too): JSON output
    is strict, and json.dumps wrote a method that never answered as ``"median_abs_error_px": NaN``."""
    if isinstance(value, dict):
        return {k: plain_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain_json(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()
    return None if isinstance(value, float) and not math.isfinite(value) else value


def summarize(run_rows: list[dict[str, Any]], frame_rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (dataset, method, condition, min_confidence): share of runs in the corridor, RMS lateral
    error over all frames, latency per frame."""
    import pandas as pd

    runs, frames = pd.DataFrame(run_rows), pd.DataFrame(frame_rows)
    keys = ["dataset", "method", "condition", "min_confidence"]
    runs["min_confidence"] = runs["min_confidence"].astype(object).where(runs["min_confidence"].notna(), "none")
    frames["min_confidence"] = frames["min_confidence"].astype(object).where(frames["min_confidence"].notna(), "none")
    out = []
    for key, group in runs.groupby(keys, sort=False):
        f = frames.merge(group[[*keys, "run"]], on=[*keys, "run"])
        abs_err = f["error_px"].dropna().abs()
        out.append(
            {
                **dict(zip(keys, key, strict=False)),
                "runs": len(group),
                "in_corridor_share": float((~group["lost"]).mean()),
                "rms_lateral_m": float(np.sqrt(np.mean(f["lateral_m"] ** 2))),
                "median_max_lateral_m": float(group["max_lateral_m"].median()),
                "no_estimate_share": float(f["estimate"].isna().mean()),
                # the method's own "no estimate" plus the answers min_confidence ignored: the frames the robot held
                "held_share": float(1 - f["steered"].astype(bool).mean()) if "steered" in f else float("nan"),
                "median_abs_error_px": float(abs_err.median()) if len(abs_err) else float("nan"),
                "median_latency_ms": float(f["latency_ms"].median()),
                "p95_latency_ms": float(f["latency_ms"].quantile(0.95)),
                "median_cpu_ms": float(f["cpu_ms"].median()) if "cpu_ms" in f else float("nan"),
                "frames": len(f),
                "has_confidence": bool(f["confidence"].notna().any()),
            }
        )
    return plain_json(out)


def write_results(
    out: Path, frame_rows: list[dict[str, Any]], run_rows: list[dict[str, Any]], meta: dict[str, Any]
) -> dict[str, Any]:
    """frames.parquet (or .csv without pyarrow), runs.csv, summary.json and the two figures."""
    import json

    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    frames = pd.DataFrame(frame_rows)
    try:
        frames.to_parquet(out / "frames.parquet", index=False)
    except ImportError:
        frames.to_csv(out / "frames.csv", index=False)
    pd.DataFrame(run_rows).to_csv(out / "runs.csv", index=False)
    summary = {"meta": meta, "summary": summarize(run_rows, frame_rows)}
    (out / "summary.json").write_text(json.dumps(plain_json(summary), indent=2, default=str, allow_nan=False))
    draw_figures(out, frames, meta)
    return summary


def draw_figures(out: Path, frames: Any, meta: dict[str, Any]) -> None:
    """trajectories.png and lateral.png of a run folder (also to redraw them from frames.parquet)."""
    cfg = SimConfig(**{k: v for k, v in meta.get("config", {}).items() if k in SimConfig.__dataclass_fields__})
    length = float(frames["s_m"].max()) + 10
    plot_trajectories(
        frames, out / "trajectories.png", TaughtPath(turning_profile(cfg, length), length), corridor_m=cfg.corridor_m
    )
    plot_lateral(frames, out / "lateral.png", corridor_m=cfg.corridor_m)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _panels(frames: Any) -> list[tuple[str, Any]]:
    """One panel per method, condition and confidence threshold, titled by them."""
    panels = []
    for (method, condition, threshold), g in frames.groupby(
        ["method", "condition", frames["min_confidence"].fillna(-1)], sort=False
    ):
        suffix = "" if threshold == -1 else f", conf >= {threshold:g}"
        panels.append((f"{method} / {condition}{suffix}", g))
    return panels


def plot_trajectories(
    frames: Any, path: Path, taught: TaughtPath | None = None, max_runs: int = 6, corridor_m: float = 1.0
) -> None:
    """Robot positions of the first runs, one panel per method and condition; taught path in grey,
    x where a run left the corridor."""
    plt = _plt()
    panels = _panels(frames)
    ncols = min(4, len(panels))
    nrows = -(-len(panels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4 * ncols, 3.6 * nrows), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (title, g) in zip(axes.flat, panels, strict=False):
        if taught is not None:
            lo, hi = g["s_m"].min() - 2, g["s_m"].max() + 2
            keep = (taught.s >= lo) & (taught.s <= hi)
            ax.plot(taught.xy[keep, 0], taught.xy[keep, 1], color="0.6", lw=3, alpha=0.5, label="taught path")
        for _run, r in list(g.groupby("run"))[:max_runs]:
            ax.plot(r["x_m"], r["y_m"], lw=1)
            if abs(r["lateral_m"].iloc[-1]) > corridor_m:
                ax.plot(r["x_m"].iloc[-1], r["y_m"].iloc[-1], "x", color="k", ms=6)
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_lateral(frames: Any, path: Path, corridor_m: float = 1.0) -> None:
    """Lateral error over travelled distance, every run, one panel per method and condition."""
    plt = _plt()
    panels = _panels(frames)
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.0 * len(panels)), squeeze=False, sharex=True)
    for ax, (title, g) in zip(axes[:, 0], panels, strict=False):
        for _, r in g.groupby("run"):
            ax.plot(r["s_m"] - r["s_m"].iloc[0], r["lateral_m"], lw=0.8)
        for side in (-corridor_m, corridor_m):
            ax.axhline(side, color="r", lw=0.5, ls="--")
        ax.set_ylabel("lateral (m)")
        ax.set_title(title, fontsize=9)
    axes[-1, 0].set_xlabel("distance travelled (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def summary_table(rows: list[dict[str, Any]]) -> str:
    """The summary rows of a simulate run as a Markdown table."""

    def number(value: Any, fmt: str) -> str:
        return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, fmt)

    lines = [
        "| data set | method | condition | min conf. | runs | in 1 m corridor | RMS lateral (m) | no estimate "
        "| held | median abs error (px) | latency ms (wall) | CPU ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['dataset']} | {r['method']} | {r['condition']} | {r['min_confidence']} | {r['runs']} | "
            f"{r['in_corridor_share']:.0%} | {r['rms_lateral_m']:.2f} | {r['no_estimate_share']:.0%} | "
            f"{number(r.get('held_share'), '.0%')} | "
            f"{number(r['median_abs_error_px'], '.0f')} | {number(r['median_latency_ms'], '.0f')} | "
            f"{number(r.get('median_cpu_ms'), '.0f')} |"
        )
    return "\n".join(lines)


def simulate_section(run_dir: str | Path) -> str:
    """A Markdown section (table + figures) for a ``tralign simulate`` run folder, for reports."""
    from tralign.errors import DataError
    from tralign.files import read_json

    path = Path(run_dir) / "summary.json"
    data: Any = read_json(path, what="simulate summary")
    problem = _summary_problem(data)
    if problem:
        # a list, or rows with a text where a share is, were a KeyError/TypeError/ValueError traceback
        raise DataError(f"not a tralign simulate summary: {problem}", path=path)
    lines = ["## Closed-loop repeat (tralign simulate)", "", summary_table(data["summary"])]
    lines += ["", "![trajectories](trajectories.png)", "", "![lateral error](lateral.png)", ""]
    return "\n".join(lines)


#: the columns of a summary row that summary_table formats as numbers (None: shown as a dash)
_NUMBER_COLUMNS = ("in_corridor_share", "rms_lateral_m", "no_estimate_share")
_OPTIONAL_NUMBER_COLUMNS = ("held_share", "median_abs_error_px", "median_latency_ms", "median_cpu_ms")
#: columns a summary of an older tralign lacks (summary_table shows a dash)
_LATER_COLUMNS = ("held_share", "median_cpu_ms")


def _summary_problem(data: Any) -> str | None:
    """What makes ``data`` (a parsed summary.json) other than what :func:`write_results` writes; None if nothing."""
    from tralign.files import is_json_number, json_kind

    if not isinstance(data, dict) or not isinstance(data.get("summary"), list):
        return f"it holds {json_kind(data)}, not an object with a 'summary' list"
    for number, row in enumerate(data["summary"], 1):
        if not isinstance(row, dict):
            return f"summary row {number} is {json_kind(row)}, not an object"
        for key in ("dataset", "method", "condition", "min_confidence", "runs", *_NUMBER_COLUMNS, *_OPTIONAL_NUMBER_COLUMNS):
            if key not in row and key not in _LATER_COLUMNS:
                return f"summary row {number} has no {key!r}"
            value = row.get(key)
            if key in _NUMBER_COLUMNS and not is_json_number(value):
                return f"summary row {number}: {key!r} is {json_kind(value)}, not a number"
            if key in _OPTIONAL_NUMBER_COLUMNS and value is not None and not is_json_number(value):
                return f"summary row {number}: {key!r} is {json_kind(value)}, not a number or null"
    return None


__all__ = [
    "draw_figures",
    "plain_json",
    "plot_lateral",
    "plot_trajectories",
    "simulate_section",
    "summarize",
    "summary_table",
    "write_results",
]
