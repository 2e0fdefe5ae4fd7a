"""Figures of a robustness run: failure rate against severity per condition, and one summary
figure per method (each cell's failure rate and its ratio to the clean rate).

Both take the tables of :mod:`tralign.evaluation.robustness_summary` (the rows of its JSON, so
the docs draw them from ``docs/results/robustness-*.json`` with the same code as the report).
A failure is no estimate or ``|error| > threshold`` (shifts ``x_live - x_map`` in px).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.layout_engine import TightLayoutEngine
from matplotlib.ticker import NullFormatter

from tralign.evaluation.robustness import CLEAN
from tralign.evaluation.robustness_summary import robustness_ratio
from tralign.reporting.figures import _colors, _label, colormap, method_label, new_figure

#: the ratio colour scale of the summary figure: 1/4 .. 16 times the clean rate
RATIO_RANGE = (0.25, 16.0)


def _conditions(cells: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(c for c in cells["condition"] if c != CLEAN))


def _interval(frame: pd.DataFrame) -> tuple[np.ndarray, np.ndarray] | None:
    if "fail_rate_lo" not in frame or frame["fail_rate_lo"].isna().all():
        return None
    rate = frame["fail_rate"].to_numpy(float)
    low = np.clip(rate - frame["fail_rate_lo"].to_numpy(float), 0, None)
    high = np.clip(frame["fail_rate_hi"].to_numpy(float) - rate, 0, None)
    return 100 * np.nan_to_num(low), 100 * np.nan_to_num(high)


def robustness_curves_figure(cells: pd.DataFrame, dataset: str, methods: Sequence[str] | None = None) -> Figure:
    """Fail % against severity, one panel per condition, every method on each (the clean rate at
    severity 0); bars are the cells' bootstrap intervals where the table has them."""
    data = cells[cells["dataset"] == dataset]
    methods = list(methods) if methods is not None else list(dict.fromkeys(data["method"]))
    conditions = _conditions(data)
    colors = _colors(methods)
    ncols = min(3, max(1, len(conditions)))
    nrows = max(1, math.ceil(len(conditions) / ncols))
    fig, axes = new_figure(nrows, ncols, figsize=(3.4 * ncols, 2.7 * nrows + 0.6), squeeze=False, sharey=True)
    top = 100 * float(np.nanmax(data["fail_rate_hi"].fillna(data["fail_rate"]).to_numpy(float))) if len(data) else 100.0
    for ax, condition in zip(axes.ravel(), conditions, strict=False):
        for k, method in enumerate(methods):
            mine = data[data["method"] == method]
            frame = pd.concat([mine[mine["condition"] == CLEAN], mine[mine["condition"] == condition]])
            frame = frame.sort_values("severity")
            if frame.empty:
                continue
            # a small horizontal offset per method keeps overlapping intervals apart
            x = frame["severity"].to_numpy(float) + 0.012 * (k - (len(methods) - 1) / 2)
            y = 100 * frame["fail_rate"].to_numpy(float)
            bars = _interval(frame)
            ax.errorbar(x, y, yerr=bars, color=colors[method], marker="o", ms=3.5, lw=1.3, capsize=2, label=method_label(method))
        ax.set_title(_label(condition), fontsize=10)
        ax.set_xlim(-0.06, 1.0)
        ax.set_ylim(0, min(100.0, max(10.0, 1.1 * top)))
        ax.set_xticks(sorted({0.0, *data["severity"].astype(float)}))
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(conditions) :]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel("fail %")
    for ax in axes[-1, :]:
        ax.set_xlabel("severity (0 = clean)")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    ncol = min(len(methods), 3)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, bbox_to_anchor=(0.5, 0.0))
    fig.suptitle(_label(f"{dataset}: failure rate against severity"), fontsize=11)
    engine = fig.get_layout_engine()
    if isinstance(engine, TightLayoutEngine):  # leave the bottom to the legend: its rows are as tall as their longest label
        rows = [labels[i : i + ncol] for i in range(0, len(labels), ncol)]
        text_lines = sum(max(label.count("\n") + 1 for label in row) for row in rows)
        engine.set(rect=(0, (0.25 + 0.14 * max(text_lines, 1)) / fig.get_size_inches()[1], 1, 0.97))
    return fig


def cell_ratio(clean: tuple[int, int], cell: tuple[int, int]) -> float | None:
    """A cell's failure rate over the clean rate, by the robustness ratio's rule (a grid of one cell)."""
    return robustness_ratio(clean, [cell])[0]


def method_summary_figure(cells: pd.DataFrame, ratios: pd.DataFrame, method: str) -> Figure:
    """One method's summary: per data set a grid of conditions x severities, each cell its
    fail % and its ratio to the clean rate (the colour, log scale), the robustness ratio and its
    interval in the panel's title."""
    data = cells[cells["method"] == method]
    datasets = list(dict.fromkeys(data["dataset"]))
    fig, axes = new_figure(1, max(1, len(datasets)), figsize=(4.2 * max(1, len(datasets)) + 0.8, 3.6), squeeze=False)
    fig.set_layout_engine("constrained")  # room for the shared colour bar, which a tight layout cannot place
    norm = LogNorm(*RATIO_RANGE)
    cmap = colormap("RdYlGn_r")
    image = None
    for ax, dataset in zip(axes[0], datasets, strict=False):
        frame = data[data["dataset"] == dataset]
        clean = frame[frame["condition"] == CLEAN]
        conditions = _conditions(frame)
        severities = sorted({float(s) for s in frame.loc[frame["condition"] != CLEAN, "severity"]})
        values = np.full((len(conditions), len(severities)), np.nan)
        clean_counts = (int(clean["failures"].iloc[0]), int(clean["n"].iloc[0])) if not clean.empty else (0, 0)
        for i, condition in enumerate(conditions):
            for j, severity in enumerate(severities):
                cell = frame[(frame["condition"] == condition) & (frame["severity"].astype(float) == severity)]
                if cell.empty:
                    continue
                ratio = cell_ratio(clean_counts, (int(cell["failures"].iloc[0]), int(cell["n"].iloc[0])))
                values[i, j] = np.nan if ratio is None else float(np.clip(ratio, *RATIO_RANGE))
                text = f"{100 * float(cell['fail_rate'].iloc[0]):.1f}%"
                if ratio is not None:
                    text += f"\n×{ratio:.1f}"
                ax.text(j, i, text, ha="center", va="center", fontsize=7.5)
        image = ax.imshow(values, cmap=cmap, norm=norm, aspect="auto")
        ax.set_xticks(range(len(severities)), [f"{s:g}" for s in severities])
        ax.set_yticks(range(len(conditions)), [_label(c) for c in conditions])
        ax.set_xlabel("severity")
        row = ratios[(ratios["dataset"] == dataset) & (ratios["method"] == method)]
        ax.set_title(_label(f"{dataset}: {_ratio_words(row)}"), fontsize=9)
    if image is not None:
        bar = fig.colorbar(image, ax=list(axes[0]), fraction=0.05, pad=0.03)
        bar.set_label("fail rate / clean fail rate")
    fig.suptitle(f"{method_label(method, width=70)}: robustness", fontsize=11)
    return fig


def _ratio_words(row: pd.DataFrame) -> str:
    if row.empty:
        return "no ratio"
    r = row.iloc[0]
    clean = r.get("clean_fail_rate")
    head = f"clean {100 * float(clean):.1f}%, " if clean is not None and not pd.isna(clean) else ""
    if r.get("ratio") is None or pd.isna(r.get("ratio")):
        return head + "ratio undefined"
    words = f"{head}ratio {float(r['ratio']):.2f}"
    if r.get("ratio_lo") is not None and not pd.isna(r.get("ratio_lo")):
        words += f" [{float(r['ratio_lo']):.2f}, {float(r['ratio_hi']):.2f}]"
    return words + (" (smoothed)" if bool(r.get("smoothed")) else "")


def ratio_figure(ratios: pd.DataFrame, methods: Sequence[str] | None = None) -> Figure:
    """The robustness ratio of every method (a row each) on every data set (a colour each), with
    its cluster-bootstrap interval; ratio 1 (the conditions cost nothing) is marked. Log scale."""
    methods = list(methods) if methods is not None else list(dict.fromkeys(ratios["method"]))
    datasets = list(dict.fromkeys(ratios["dataset"]))
    colors = _colors(datasets)
    labels = [method_label(m) for m in methods]  # a long spec is broken into lines
    lines = [label.count("\n") + 1 for label in labels]
    # a row as tall as its label
    height = 0.45 * sum(max(1.0, 0.5 * n) for n in lines) * max(1, len(datasets)) ** 0.5
    fig, ax = new_figure(1, 1, figsize=(6.4, 0.9 + height))
    for k, dataset in enumerate(datasets):
        frame = ratios[ratios["dataset"] == dataset].set_index("method")
        rows = [m for m in methods if m in frame.index and not pd.isna(frame.loc[m, "ratio"])]
        if not rows:
            continue
        y = np.array([methods.index(m) for m in rows], float) + 0.18 * (k - (len(datasets) - 1) / 2)
        x = frame.loc[rows, "ratio"].to_numpy(float)
        lo = frame.loc[rows, "ratio_lo"].to_numpy(float) if "ratio_lo" in frame else np.full(len(rows), np.nan)
        hi = frame.loc[rows, "ratio_hi"].to_numpy(float) if "ratio_hi" in frame else np.full(len(rows), np.nan)
        bars = np.vstack([np.nan_to_num(x - lo), np.nan_to_num(hi - x)]).clip(0)
        ax.errorbar(x, y, xerr=bars, fmt="o", ms=4.5, capsize=2.5, color=colors[dataset], label=_label(dataset))
        for xi, yi, m in zip(x, y, rows, strict=True):
            mark = "*" if bool(frame.loc[m, "smoothed"]) else ""
            ax.annotate(f"{xi:.2f}{mark}", (xi, yi), xytext=(4, 3), textcoords="offset points", fontsize=7.5)
    ax.axvline(1.0, color="0.4", lw=0.8, ls="--")
    ax.set_xscale("log")
    low, high = ax.get_xlim()
    ticks = [t for t in (0.25, 0.5, 0.75, 1, 1.5, 2, 3, 4, 6, 8, 12, 16, 32) if low <= t <= high]
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])  # plain numbers, not mathtext powers of ten
    ax.set_yticks(range(len(methods)), labels)
    # the first and last rows keep room for their labels' lines above and below (top to bottom after the inversion)
    pad = [max(0.5, 0.22 * lines[i]) for i in (0, -1)] if lines else [0.5, 0.5]
    ax.set_ylim(len(methods) - 1 + pad[1], -pad[0])
    ax.set_xlabel("robustness ratio (mean grid fail % / clean fail %), 95 % interval")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="best")
    fig.suptitle("Robustness ratio per method (* smoothed: no clean failure)", fontsize=10)
    return fig
