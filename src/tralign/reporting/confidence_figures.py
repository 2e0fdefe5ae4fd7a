"""Figures of what a confidence buys: risk-coverage curves and reliability diagrams."""

from __future__ import annotations

import math
from collections.abc import Sequence

import pandas as pd
from matplotlib.figure import Figure

from tralign.evaluation.confidence import Calibration, calibration_table, run_risk_coverage
from tralign.evaluation.metrics import DEFAULT_THRESHOLD
from tralign.reporting.figures import _colors, _label, _methods, colormap, method_label, new_figure


def risk_coverage_figure(results: pd.DataFrame, dataset: str, threshold: float = DEFAULT_THRESHOLD) -> Figure:
    """Failure rate among the kept pairs vs the share kept, dropping the least confident first;
    a pair without an estimate is a failure and the least confident. Methods without any
    confidence are left out."""
    data = results[results["dataset"] == dataset]
    methods = [
        m for m in _methods(data) if pd.to_numeric(data.loc[data["method"] == m, "confidence"], errors="coerce").notna().any()
    ]
    colors = _colors(methods)
    fig, ax = new_figure(figsize=(6.4, 4.0))
    for method in methods:
        rc = run_risk_coverage(data[data["method"] == method], threshold)
        if rc.n == 0:
            continue
        ax.step(
            100 * rc.coverage,
            100 * rc.risk,
            where="post",
            color=colors[method],
            label=f"{method_label(method)} (AURC {100 * rc.aurc:.1f} %)",
        )
    ax.axvline(90, color="0.4", ls="--", lw=0.8)
    ax.set_xlim(0, 100)
    ax.set_ylim(0, None)
    ax.set_xlabel("coverage % (most confident pairs kept)")
    ax.set_ylabel(f"fail % among kept (>{threshold:g} px or none)")
    ax.set_title(_label(f"{dataset}: risk-coverage"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def reliability_figure(
    frames: Sequence[tuple[str, pd.DataFrame, Calibration | None]],
    threshold: float = DEFAULT_THRESHOLD,
    n_bins: int = 10,
    title: str = "reliability diagram",
) -> Figure:
    """Accuracy (|error| <= threshold) per confidence bin against the bin's mean confidence,
    one line per ``(label, run frame of one method, calibration or None)``; the diagonal is
    perfect calibration. Marker area grows with the bin's number of pairs."""
    fig, ax = new_figure(figsize=(4.8, 4.6))
    ax.plot([0, 1], [0, 1], color="0.5", ls="--", lw=0.8)
    cmap = colormap("tab10")
    for k, (label, frame, cal) in enumerate(frames):
        bins = calibration_table(frame, threshold, cal, n_bins)
        full = bins.counts > 0
        ece = bins.ece
        ax.plot(
            bins.mean_confidence[full],
            bins.accuracy[full],
            "-o",
            color=cmap(k % 10),
            ms=3,
            label=_label(f"{label} (ECE {ece:.3f})" if math.isfinite(ece) else f"{label} (ECE –, no estimate)"),
        )
        ax.scatter(bins.mean_confidence[full], bins.accuracy[full], s=4 + 2 * bins.counts[full], color=cmap(k % 10), alpha=0.35)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("confidence")
    ax.set_ylabel(f"share with |error| ≤ {threshold:g} px")
    ax.set_title(_label(title))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return fig
