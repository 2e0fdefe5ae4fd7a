"""Figures draw what the statistics say, and save as PNG and SVG."""

from __future__ import annotations

import numpy as np
import pytest

from test_stats import results_frame
from tralign.evaluation import stats
from tralign.reporting import figures


def run_frame():
    rng = np.random.default_rng(0)
    rows = []
    for method, scale in (("good", 5.0), ("bad", 60.0)):
        for i in range(40):
            e = float(rng.exponential(scale))
            missing = method == "bad" and i % 10 == 0
            rows.append(
                {
                    "method": method,
                    "pair_id": f"p{i}",
                    "position": i % 8,
                    "sequence": f"t{i // 8}",
                    "condition": ["day", "night"][i % 2],
                    "abs_error": None if missing else e,
                    "estimate": e,
                    "status": "no-estimate" if missing else "ok",
                }
            )
    return results_frame(rows)


def test_threshold_curve_figure_plots_the_failure_rates():
    frame = run_frame()
    fig = figures.threshold_curve_figure(frame, "d", max_threshold=200)
    curve = stats.threshold_curve(frame, np.arange(0, 201, 1.0))
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")}
    assert set(lines) == {"good", "bad"}
    for method, line in lines.items():
        expected = 100 * curve[curve["method"] == method]["fail_rate"].to_numpy()
        assert np.allclose(line.get_ydata(), expected)
    assert lines["bad"].get_ydata()[-1] >= 10.0  # the 4 no-estimate pairs never succeed


def test_error_cdf_ends_at_coverage():
    fig = figures.error_cdf_figure(run_frame(), "d")
    ends = {ln.get_label(): ln.get_ydata()[-1] for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")}
    assert ends == pytest.approx({"good": 1.0, "bad": 0.9})


def test_condition_box_and_violin():
    frame = run_frame()
    fig = figures.condition_box_figure(frame, "d")
    # 2 methods x (all, day, night), as the thesis's Day / Night / All columns
    assert len(fig.axes[0].patches) == 6
    assert fig.axes[0].get_legend() is not None
    violin = figures.condition_box_figure(frame, "d", kind="violin")
    assert len(violin.axes[0].collections) >= 4
    many = frame.assign(condition=[f"c{i % 9}" for i in range(len(frame))])
    fig = figures.condition_box_figure(many, "d")
    title = fig.axes[0].get_title()
    # one box per method over all pairs, and the title says exactly that (no "per condition")
    assert len(fig.axes[0].patches) == 2 and "over all condition values (9" in title and "per condition" not in title
    named_all = frame.assign(condition=["all" if c == "night" else c for c in frame["condition"]])
    legend = figures.condition_box_figure(named_all, "d").axes[0].get_legend()
    # the overall box, then the condition called "all": two legend entries "all" before
    assert [t.get_text() for t in legend.get_texts()] == ["all", "all (condition)", "day"]


def test_position_figure_heat_map_values():
    frame = run_frame()
    fig = figures.position_figure(frame, "d", threshold=35)
    image = fig.axes[1].images[0].get_array()
    fails = (
        frame.assign(f=stats.failures(frame, 35)).pivot_table(index="method", columns="position", values="f").loc[["good", "bad"]]
    )
    assert np.allclose(np.asarray(image), 100 * fails.to_numpy())


def test_svg_output_is_reproducible(tmp_path):
    frame = run_frame()
    a = figures.save(figures.threshold_curve_figure(frame, "d"), tmp_path / "a", formats=("svg",))[0]
    b = figures.save(figures.threshold_curve_figure(frame, "d"), tmp_path / "b", formats=("svg",))[0]
    assert a.read_bytes() == b.read_bytes()


def test_save_lays_out_once_and_grows_the_file_only_for_text_wider_than_the_figure(tmp_path):
    from PIL import Image

    frame = run_frame()
    fig = figures.threshold_curve_figure(frame, "d")
    width, height = (fig.get_size_inches() * figures.DPI).round().astype(int)
    png, svg = figures.save(fig, tmp_path / "plain")
    assert Image.open(png).size == (width, height) and fig.get_layout_engine() is None
    assert svg.read_text().count("<svg") == 1
    # a title far wider than the figure is kept whole, as bbox_inches="tight" kept it
    wide = figures.threshold_curve_figure(
        frame.assign(dataset="a-very-long-data-set-name " * 6), "a-very-long-data-set-name " * 6
    )
    (png,) = figures.save(wide, tmp_path / "wide", formats=("png",))
    assert Image.open(png).size[0] > width * 1.5


def test_log_axes_label_plain_numbers_and_positions_bars_are_one_path():
    frame = run_frame()
    fig = figures.error_cdf_figure(frame, "d")
    fig.canvas.draw()
    labels = [t.get_text() for t in fig.axes[0].get_xticklabels() if t.get_text()]
    assert labels and all("$" not in t for t in labels) and {"1", "10"} <= set(labels)
    fig = figures.position_figure(frame, "d", threshold=35)
    (bars,) = fig.axes[0].patches
    heights = bars.get_path().vertices.reshape(-1, 5, 2)[:, 1, 1]  # each rectangle: 4 corners and its close
    expected = (
        100 * frame.assign(f=stats.failures(frame, 35)).groupby(["method", "position"])["f"].mean().groupby("position").mean()
    )
    assert np.allclose(heights, expected.to_numpy())


def test_save_lays_out_in_one_pass_what_the_tight_engine_lays_out_in_two(tmp_path):
    frame = run_frame()
    for make in (figures.threshold_curve_figure, figures.condition_box_figure, figures.position_figure):
        engine_fig, saved_fig = make(frame, "d"), make(frame, "d")
        engine_fig.get_layout_engine().execute(engine_fig)
        figures.save(saved_fig, tmp_path / make.__name__, formats=("png",))
        assert [ax.get_position().bounds for ax in saved_fig.axes] == [ax.get_position().bounds for ax in engine_fig.axes]


def test_a_long_method_spec_is_labelled_whole_on_lines_of_about_the_label_width():
    from tralign.reporting.figures import LABEL_WIDTH, method_label

    assert method_label("grief-xfeat:scale=0.5") == "grief-xfeat:scale=0.5"
    spec = "fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat:template=both,mimic=0|1|1,xfeat_runtime=onnx"
    label = method_label(spec)
    assert label.replace("\n", "") == spec and label.count("\n") >= 2
    assert all(len(line) <= LABEL_WIDTH for line in label.splitlines())
    assert all(line[-1] in "|,+" for line in label.splitlines()[:-1])  # broken only after a separator
    assert method_label("x" * 60) == "x" * 60  # nothing to break at: one line
    assert method_label("a$b") == r"a\$b"  # no mathtext


def test_a_method_without_any_estimate_is_a_curve_at_0_in_the_error_cdf():
    # it was left out of the figure, which then showed only the methods that answered
    frame = run_frame()
    silent = frame[frame["method"] == "good"].assign(method="silent", status="no-estimate", abs_error=np.nan)
    fig = figures.error_cdf_figure(results_frame(list(frame.to_dict("records")) + list(silent.to_dict("records"))), "d")
    lines = {ln.get_label(): ln.get_ydata() for ln in fig.axes[0].get_lines() if not ln.get_label().startswith("_")}
    assert set(lines) == {"good", "bad", "silent (no estimate)"}
    assert np.all(np.asarray(lines["silent (no estimate)"]) == 0)
