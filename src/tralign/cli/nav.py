"""``tralign nav``: simulate a robot steering by each method's estimates along each traversal."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from tralign.cli.app import app
from tralign.cli.common import OutputFormat

if TYPE_CHECKING:
    import pandas as pd


def map_image_width(results: pd.DataFrame, dataset: str) -> int:
    """The width (px) of the first readable map image of ``dataset``'s rows (only its header is read)."""
    from PIL import Image

    from tralign.errors import DataError

    tried = []
    for path in dict.fromkeys(results["map_path"].dropna().astype(str)):
        try:
            with Image.open(path) as img:
                return int(img.width)
        except (OSError, ValueError):
            tried.append(path)
            if len(tried) == 3:
                break
    where = f" (tried {', '.join(tried)})" if tried else " (the run names no map image)"
    raise DataError(f"cannot read the image width of data set {dataset!r}{where}: give --width-px")


@app.command("nav")
def nav_command(
    run_dir: Path = typer.Argument(..., help="Run folder written by `tralign evaluate`."),
    step_m: float = typer.Option(0.5, help="Distance between map images (m)."),
    hfov_deg: float = typer.Option(70.0, help="Camera horizontal field of view (deg)."),
    width_px: int = typer.Option(
        None, help="Image width (px) of the shifts; default: read from each data set's first map image in the run."
    ),
    depth_m: float = typer.Option(10.0, help="Typical distance of the scenery (m)."),
    gain: float = typer.Option(0.5, help="Share of the measured heading error corrected per step (0 to 2)."),
    corridor_m: float = typer.Option(1.0, help="Lateral offset at which the robot counts as lost (m)."),
    fmt: OutputFormat = typer.Option("table", "--format", "-f", help="Output format."),
) -> None:
    """Replay each traversal (places in position order) with a bearing-only steering model.

    See tralign.nav.steering for the model and its assumptions. Per method: traversals,
    share of them that left the corridor, and the median and worst lateral offset.
    """
    import pandas as pd

    from tralign.errors import DataError
    from tralign.evaluation.store import require_results
    from tralign.nav.steering import SteeringModel, simulate_run

    results = require_results(run_dir)
    model = SteeringModel(
        step_m=step_m,
        width_px=1 if width_px is None else width_px,
        hfov_deg=hfov_deg,
        depth_m=depth_m,
        gain=gain,
        corridor_m=corridor_m,
    )
    # A shift is an angle only through the image width: a fixed 1024 px made a 640-px camera's errors
    # 1.6x too small an angle, without a word. Each data set is replayed at its own width.
    parts = []
    for dataset, frame in results.groupby("dataset", sort=False):
        if not frame["gt"].notna().any():
            continue  # nothing to replay there (the error below names it)
        width = width_px if width_px is not None else map_image_width(frame, str(dataset))
        parts.append(simulate_run(frame, replace(model, width_px=width)))
    per_traversal = pd.concat(parts, ignore_index=True) if parts else simulate_run(results, model)
    if per_traversal.empty:  # the replayed errors are estimate - gt: a run without gt has none
        raise DataError("no pair with ground truth: nav replays each estimate's error (estimate - gt)", path=run_dir)
    # a run with synthetic renditions gets a row per condition; a plain run keeps its columns
    by = ["dataset", "method", "condition"] if (per_traversal["condition"] != "clean").any() else ["dataset", "method"]
    table = (
        per_traversal.groupby(by, sort=False)
        .agg(
            traversals=("sequence", "size"),
            lost_share=("lost", "mean"),
            median_max_offset_m=("max_offset_m", "median"),
            worst_offset_m=("max_offset_m", "max"),
            steps=("steps", "sum"),
            held_steps=("held_steps", "sum"),
        )
        .reset_index()
    )
    # "no estimate" keeps the heading: counted, so that a method that stays on the path by
    # rarely answering is told from one that answers right
    table["no_estimate_share"] = table.pop("held_steps") / table.pop("steps")
    from tralign.reporting.formats import FORMATS
    from tralign.reporting.output import render
    from tralign.reporting.tables import Formatter, Table, fmt_2, fmt_int, fmt_pct

    if fmt not in FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(FORMATS)}")
    shown = table.rename(
        columns={
            "traversals": "traversals",
            "lost_share": "lost %",
            "median_max_offset_m": "median max offset m",
            "worst_offset_m": "worst offset m",
            "no_estimate_share": "no estimate %",
        }
    )
    formats: dict[str, Formatter] = {
        "traversals": fmt_int,
        "lost %": fmt_pct,
        "median max offset m": fmt_2,
        "worst offset m": fmt_2,
        "no estimate %": fmt_pct,
    }
    note = (
        f"Lost: the lateral offset left the ±{corridor_m:g} m corridor at some step of the traversal. "
        "No estimate: share of the steps without one, where the robot kept its heading."
    )
    print(render(Table("", shown, formats, note=note, n_text_columns=len(by)), fmt, raw=table), end="" if fmt == "csv" else "\n")
