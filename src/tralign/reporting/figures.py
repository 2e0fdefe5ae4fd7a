"""Figures of a run (matplotlib, saved as PNG and SVG).

Errors are absolute errors of shifts ``x_live - x_map`` in px (tralign's sign convention);
a pair with no estimate is a failure: it never counts as correct in the CDF and threshold
curves (so they may stay below 1) and it has no error to draw in box plots.

Every ``*_figure`` function returns a ``matplotlib.figure.Figure`` (made outside pyplot, see
:func:`blank_figure`); :func:`save` lays it out once and writes it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # headless: figures are files, never windows

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.layout_engine import TightLayoutEngine
from matplotlib.patches import PathPatch, Rectangle
from matplotlib.path import Path as MplPath
from matplotlib.ticker import LogFormatter

from tralign.evaluation.metrics import DEFAULT_THRESHOLD, group_names
from tralign.evaluation.stats import errors_of, failures, iter_groups, scored, threshold_curve

#: beyond this many conditions, box plots show only "all" (otherwise they are unreadable)
MAX_BOX_GROUPS = 6
#: resolution of the PNG files (and of the page's embedded figures)
DPI = 110


def blank_figure(figsize: tuple[float, float]) -> Figure:
    """A figure outside pyplot (no figure manager to leak or close) with a tight layout, which
    :func:`save` computes once. Its dpi is the PNG's, so the text the layout measures is not
    measured again for the PNG."""
    fig = Figure(figsize=figsize, dpi=DPI, layout="tight")
    FigureCanvasAgg(fig)
    return fig


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize: tuple[float, float], **subplots: Any) -> tuple[Figure, Any]:
    """:func:`blank_figure` with a grid of axes, as ``plt.subplots`` gives them."""
    fig = blank_figure(figsize)
    return fig, fig.subplots(nrows, ncols, **subplots)


class PlainLogFormatter(LogFormatter):
    """Log-axis tick labels as plain numbers (0.1, 1, 10, 100) where matplotlib's default writes
    powers of ten in mathtext: parsing those labels was the largest share of a figure's text cost."""

    def __call__(self, x: float, pos: int | None = None) -> str:
        label = super().__call__(x, pos)  # decides which ticks get a label
        return self.fix_minus(f"{x:g}") if label else label


def plain_log_labels(axis: Any, minor: bool = True) -> None:
    """Plain-number labels on a log or symlog ``axis`` (minor ticks too, where matplotlib labels them)."""
    axis.set_major_formatter(PlainLogFormatter())
    if minor:
        axis.set_minor_formatter(PlainLogFormatter(labelOnlyBase=False))


def colormap(name: str) -> Any:
    return matplotlib.colormaps[name]


def save(fig: Figure, path_stem: str | Path, formats: Sequence[str] = ("png", "svg"), dpi: int = DPI) -> list[Path]:
    """Write ``fig`` as ``<stem>.png`` and ``<stem>.svg`` (or other formats); close it.

    A figure with a layout engine is laid out once here and then drawn once per format, where
    ``bbox_inches="tight"`` (still used for a figure without one) draws it twice per format.
    """
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    bbox: Any = "tight"
    engine, get_renderer = fig.get_layout_engine(), getattr(fig.canvas, "get_renderer", None)
    if engine is not None and get_renderer is not None:
        params = engine.get() if isinstance(engine, TightLayoutEngine) else {}
        if params and tuple(params["rect"] or ()) in ((), (0, 0, 1, 1)):
            # Figure.tight_layout measures every axes once; the engine's own execute() measures
            # them twice, since its rect (0, 0, 1, 1) sends it through a second pass that only
            # recomputes the margins the first pass found (same subplot parameters, same files)
            fig.tight_layout(pad=params["pad"], h_pad=params["h_pad"], w_pad=params["w_pad"])
        else:
            engine.execute(fig)
        fig.set_layout_engine(None)  # else each savefig lays the figure out again, with a draw of its own
        # a layout cannot shrink text wider than the figure (a long title or legend): the file
        # then grows to show all of it, as bbox_inches="tight" did
        tight = fig.get_tightbbox(get_renderer())
        width, height = fig.get_size_inches()
        inside = tight.x0 >= -0.01 and tight.y0 >= -0.01 and tight.x1 <= width + 0.01 and tight.y1 <= height + 0.01
        bbox = None if inside else tight.padded(matplotlib.rcParams["savefig.pad_inches"])
    paths = []
    for fmt in formats:
        path = stem.with_suffix(f".{fmt}")
        # a fixed hash salt and no date keep SVG files identical between runs of the same data
        with matplotlib.rc_context({"svg.hashsalt": "tralign"}):
            fig.savefig(path, dpi=dpi, bbox_inches=bbox, metadata={"Date": None} if fmt in ("svg", "pdf") else None)
        paths.append(path)
    if getattr(fig.canvas, "manager", None) is not None:  # a pyplot figure from a caller
        import matplotlib.pyplot as plt

        plt.close(fig)
    return paths


def _label(text: object) -> str:
    """User text for a matplotlib label: a ``$`` would otherwise start mathtext (and may fail to parse)."""
    return str(text).replace("$", r"\$")


#: a method's spec longer than this many characters is broken into lines in tick labels and legends
LABEL_WIDTH = 40


def method_label(method: object, width: int = LABEL_WIDTH) -> str:
    """A method's spec for a tick label or a legend: whole, broken after its own separators (``|``, ``,``, ``+``)
    into lines of about ``width`` characters, so that a fused spec does not push the axes aside."""
    text = _label(method)
    if len(text) <= width:
        return text
    lines = [""]
    for part in re.split(r"(?<=[|,+])", text):
        if lines[-1] and len(lines[-1]) + len(part) > width:
            lines.append(part)
        else:
            lines[-1] += part
    return "\n".join(lines)


def _colors(methods: Sequence[str]) -> dict[str, Any]:
    cmap = colormap("tab10" if len(methods) <= 10 else "tab20")
    return {m: cmap(i % cmap.N) for i, m in enumerate(methods)}


def _methods(frame: pd.DataFrame) -> list[str]:
    return list(frame["method"].unique())


def error_cdf_figure(results: pd.DataFrame, dataset: str, threshold: float = DEFAULT_THRESHOLD) -> Figure:
    """Empirical CDF of |error| per method over all attempted pairs (log x); failures by
    no-estimate sit at infinity, so each curve ends at that method's coverage."""
    data = scored(results[results["dataset"] == dataset])
    methods = _methods(data)
    colors = _colors(methods)
    fig, ax = new_figure(figsize=(6.4, 4.0))
    for method in methods:
        frame = data[data["method"] == method]
        e = np.sort(errors_of(frame))
        if len(frame) == 0:
            continue
        if len(e) == 0:
            # it failed every pair: a curve at 0, not a method missing from the figure
            ax.axhline(0, label=f"{method_label(method)} (no estimate)", color=colors[method], lw=2.5)
            continue
        y = np.arange(1, len(e) + 1) / len(frame)
        ax.step(np.maximum(e, 0.1), y, where="post", label=method_label(method), color=colors[method])
    ax.axvline(threshold, color="0.4", ls="--", lw=0.8)
    ax.text(threshold, 0.02, f" {threshold:g} px", color="0.3", fontsize=8)
    ax.set_xscale("log")
    plain_log_labels(ax.xaxis)
    ax.set_xlim(0.1, None)
    ax.set_ylim(0, 1)
    ax.set_xlabel("|error| (px, log scale)")
    ax.set_ylabel("share of pairs with |error| ≤ x")
    ax.set_title(_label(f"{dataset}: error CDF"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="upper left")
    return fig


def threshold_curve_figure(
    results: pd.DataFrame, dataset: str, max_threshold: float = 200.0, threshold: float = DEFAULT_THRESHOLD
) -> Figure:
    """Failure rate vs error threshold ``t = 0..max_threshold`` px per method (BearNav style)."""
    curve = threshold_curve(results[results["dataset"] == dataset], np.arange(0, max_threshold + 1, 1.0))
    methods = _methods(curve)
    colors = _colors(methods)
    fig, ax = new_figure(figsize=(6.4, 4.0))
    for method in methods:
        c = curve[curve["method"] == method]
        ax.plot(c["threshold"], 100 * c["fail_rate"], label=method_label(method), color=colors[method])
    ax.axvline(threshold, color="0.4", ls="--", lw=0.8)
    ax.set_xlim(0, max_threshold)
    ax.set_ylim(0, 100)
    ax.set_xlabel("error threshold t (px)")
    ax.set_ylabel("fail % (|error| > t or no estimate)")
    ax.set_title(_label(f"{dataset}: failure rate vs threshold"))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2, loc="upper right")
    return fig


def condition_box_figure(results: pd.DataFrame, dataset: str, by: str = "condition", kind: str = "box") -> Figure:
    """Box (or violin) plots of |error| per method, one box per group of ``by`` (symlog y)."""
    if kind not in ("box", "violin"):
        raise ValueError("kind must be 'box' or 'violin'")
    data = scored(results[results["dataset"] == dataset])
    methods = _methods(data)
    n_groups = len(group_names(data, by))
    what = f"per {by}"
    if n_groups > MAX_BOX_GROUPS:
        # too many boxes to read: one box of all pairs per method, and the title says so (the
        # groups' frames, which would not be drawn, are not made)
        what = f"over all {by} values ({n_groups}: too many for one box each)"
        groups = [("all", data)]
    else:
        groups = list(iter_groups(data, by))
        if len(groups) == 2:
            groups = groups[1:]  # one group only: it is the same as "all"
    width = 0.8 / len(groups)
    cmap = colormap("Set2")
    fig, ax = new_figure(figsize=(max(6.4, 0.7 * len(methods) * len(groups) + 2), 4.2))
    handles = []
    for gi, (group, frame) in enumerate(groups):
        pos = np.arange(len(methods)) + (gi - (len(groups) - 1) / 2) * width
        values = [errors_of(frame[frame["method"] == m]) for m in methods]
        keep = [i for i, v in enumerate(values) if len(v)]
        if not keep:
            continue
        vals, where = [values[i] for i in keep], pos[keep]
        color = cmap(gi % cmap.N)
        if kind == "box":
            art = ax.boxplot(
                vals,
                positions=where,
                widths=width * 0.85,
                patch_artist=True,
                showfliers=True,
                flierprops={"markersize": 2},
                medianprops={"color": "black"},
            )
            for patch in art["boxes"]:
                patch.set_facecolor(color)
        else:
            art = ax.violinplot(vals, positions=where, widths=width * 0.9, showmedians=True)
            for body in art["bodies"]:
                body.set_facecolor(color)
                body.set_alpha(0.7)
        # a group called "all" (a condition named so) apart from the overall box, which comes first
        shown = f"{group} ({by})" if group == "all" and gi > 0 else group
        handles.append(Rectangle((0, 0), 1, 1, color=color, label=_label(shown)))
    ax.set_yscale("symlog", linthresh=1.0)
    plain_log_labels(ax.yaxis, minor=False)  # symlog labels no minor ticks
    ax.set_xticks(np.arange(len(methods)), [method_label(m) for m in methods], rotation=30, ha="right")
    ax.set_ylabel("|error| (px, symlog)")
    ax.set_title(_label(f"{dataset}: |error| {what}, pairs with an estimate"))
    ax.grid(axis="y", alpha=0.3)
    if len(handles) > 1:
        ax.legend(handles=handles, fontsize=8, title=by)
    return fig


def position_figure(results: pd.DataFrame, dataset: str, threshold: float = DEFAULT_THRESHOLD) -> Figure:
    """Which places are hard: failure rate per position for each method (heat map), and
    averaged over methods (bars on top). Failure = no estimate or |error| > threshold."""
    data = scored(results[results["dataset"] == dataset])
    data = data.assign(_fail=failures(data, threshold), _pos=pd.to_numeric(data["position"], errors="coerce"))
    methods = _methods(data)
    table = data.pivot_table(index="method", columns="_pos", values="_fail", aggfunc="mean").reindex(methods)
    positions = list(table.columns)
    # 0.07 in (8 px) per position, what the heat map had when the figure was 0.09 in per position
    # wide and matplotlib's default side margins, cropped on saving, took the rest
    width, height = max(6.4, 0.07 * len(positions) + 3), 1.2 + 0.32 * len(methods) + 1.4
    fig = blank_figure((width, height))
    # the colour bar gets its own grid column, spanning both rows: tight layout then places all three axes
    grid = fig.add_gridspec(2, 2, height_ratios=[1, max(1.5, 0.25 * len(methods))], width_ratios=[width - 0.6, 0.17])
    top = fig.add_subplot(grid[0, 0])
    ax = fig.add_subplot(grid[1, 0], sharex=top)
    top.tick_params(labelbottom=False)
    x = np.arange(len(positions))
    # the bars as one path, not a Rectangle per position: hundreds of patches cost more to add
    # and draw than the rest of the figure
    heights = 100 * table.mean(axis=0).to_numpy(float)
    drawn = np.isfinite(heights)
    left, right, h = x[drawn] - 0.45, x[drawn] + 0.45, heights[drawn]
    zero = np.zeros(len(h))
    bars = np.stack([np.column_stack(c) for c in ((left, zero), (left, h), (right, h), (right, zero))], axis=1)
    if len(bars):
        # add_artist, not add_patch: both limits are set below, and add_patch would first walk
        # the path's thousands of segments to widen the data limits they replace
        top.add_artist(PathPatch(MplPath.make_compound_path_from_polys(bars), facecolor="0.45", edgecolor="none"))
    top.set_xlim(-0.5, len(positions) - 0.5)
    top.set_ylabel("mean\nfail %", fontsize=8)
    top.set_ylim(0, 100)
    top.set_title(_label(f"{dataset}: failure rate per position (|error| > {threshold:g} px or no estimate)"))
    cmap = colormap("Reds").with_extremes(bad="0.8")  # grey: that method has no pair at that position
    # "none": the SVG embeds the methods x positions pixels as they are (the PNG is the same as with "nearest")
    im = ax.imshow(
        np.ma.masked_invalid(100 * table.to_numpy(float)),
        aspect="auto",
        cmap=cmap,
        vmin=0,
        vmax=100,
        interpolation="none",
        extent=(-0.5, len(positions) - 0.5, len(methods) - 0.5, -0.5),
    )
    ax.set_yticks(np.arange(len(methods)), [method_label(m) for m in methods], fontsize=8)
    step = max(1, len(positions) // 20)
    ax.set_xticks(x[::step], [f"{p:g}" for p in positions[::step]], fontsize=8)
    ax.set_xlabel("position along the path")
    fig.colorbar(im, cax=fig.add_subplot(grid[:, 1]), label="fail %")
    return fig
