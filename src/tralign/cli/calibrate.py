"""``tralign calibrate``: fit confidence -> P(success) on one run, check it on another."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from tralign.cli.app import app
from tralign.cli.common import number_range
from tralign.evaluation.protocol import DEFAULT_THRESHOLD

if TYPE_CHECKING:
    import pandas as pd


@app.command("calibrate")
def calibrate_command(
    run_dir: Path = typer.Argument(..., help="Run folder to fit on (e.g. the Michigan run)."),
    method: str = typer.Option(..., "--method", "-m", help="Method (spec as in the run) whose confidence is calibrated."),
    out: Path = typer.Option(..., "--out", "-o", help="Calibration file (JSON) to write."),
    check: list[Path] = typer.Option([], "--check", help="Run folder(s) of OTHER data to measure the calibration on."),
    dataset: str = typer.Option(None, "--dataset", help="Fit on this data set of the run only (default: all of it)."),
    figure: Path = typer.Option(None, "--figure", help="Write a reliability diagram (PNG + SVG, this path stem)."),
    threshold: float = typer.Option(
        DEFAULT_THRESHOLD, help="Success means |error| <= threshold px.", callback=number_range(0, low_open=True)
    ),
    bins: int = typer.Option(10, min=1, help="Equal-width confidence bins of the diagram and the ECE."),
) -> None:
    """Isotonic fit of METHOD's confidence to the probability that |error| <= threshold on RUN_DIR;
    prints the ECE before and after, on the fitting run and on each --check run (one JSON object).
    Apply the file with `tralign summary RUN --calibration FILE`."""
    from tralign.evaluation.confidence import calibration_table, fit_calibration
    from tralign.evaluation.store import require_results

    def frame_of(path: Path, ds: str | None = None) -> pd.DataFrame:
        frame = require_results(path)
        frame = frame[frame["method"] == method]
        return frame[frame["dataset"] == ds] if ds else frame

    train = frame_of(run_dir, dataset)
    if train.empty:
        raise typer.BadParameter(f"no results of method {method!r}{' on ' + dataset if dataset else ''} in {run_dir}")
    cal = fit_calibration(train, method, threshold, fitted_on=f"{run_dir}{':' + dataset if dataset else ''}")
    if len(set(cal.y.tolist())) == 1:
        # every pair failed or every pair succeeded: the fit maps every confidence to one value,
        # which ties the whole ranking (AURC then reads as if the confidence knew nothing)
        outcome = "succeeded" if cal.y[0] == 1 else "failed"
        raise typer.BadParameter(
            f"every one of the {cal.n} pairs of {method!r} in {run_dir} {outcome} at {threshold:g} px: a calibration "
            "fitted on it maps every confidence to one value; fit on a run with both successes and failures"
        )
    # every --check run read before the file is written: a bad one must not cost an existing file
    checks = {p: frame_of(p) for p in check}
    for path, frame in checks.items():
        if frame.empty:
            raise typer.BadParameter(f"no results of method {method!r} in {path}")
    cal.save(out)
    report: dict[str, Any] = {
        "method": method,
        "threshold": threshold,
        "fitted_on": cal.fitted_on,
        "n_fit": cal.n,
        "file": str(out),
        "runs": [],
    }
    panels = []
    for label, path in [("fit", run_dir), *[("check", p) for p in check]]:
        frame = train if label == "fit" else checks[path]
        raw, fitted = calibration_table(frame, threshold, None, bins), calibration_table(frame, threshold, cal, bins)
        report["runs"].append(
            {"role": label, "run": str(path), "n": int(raw.counts.sum()), "ece_raw": raw.ece, "ece_calibrated": fitted.ece}
        )
        # on the fitting run the isotonic map is calibrated by construction: only its raw curve is informative
        panels += [(f"{path.name} raw", frame, None)] + ([(f"{path.name} calibrated", frame, cal)] if label == "check" else [])
    if figure is not None:
        from tralign.reporting.confidence_figures import reliability_figure
        from tralign.reporting.figures import save

        save(reliability_figure(panels, threshold, bins, title=f"calibrated on {Path(cal.fitted_on).name}"), figure)
        report["figure"] = str(figure)
    print(json.dumps(report, indent=2))
