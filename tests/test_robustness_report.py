"""The robustness section of ``tralign report`` and its figures, on a toy run with known results."""

from __future__ import annotations

import re

import pandas as pd
import pytest
from typer.testing import CliRunner

from robustness_helpers import RATIOS, toy_results
from test_report import write_run
from tralign.cli.main import app
from tralign.evaluation.robustness_summary import robustness_summary
from tralign.evaluation.store import RunStore
from tralign.reporting.robustness_figures import method_summary_figure, ratio_figure, robustness_curves_figure
from tralign.reporting.robustness_report import ratio_tables, robustness_section


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("rob") / "run"
    store = RunStore(run)
    store.append(toy_results().to_dict(orient="records"))
    store.write_meta({"created": "2026-01-01", "datasets": {"toy": {"root": "/nowhere", "pairs": 50}}, "invocations": []})
    return run


def test_report_of_a_robustness_run_has_its_section_and_figures(toy_run, tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(
        app, ["report", str(toy_run), "--out", str(out), "--no-match-views", "--resamples", "99", "-j", "1"]
    )
    assert result.exit_code == 0, result.output
    page = (out / "index.html").read_text()
    md = (out / "tables.md").read_text()
    assert ">Robustness</h2>" in page and "## Robustness" in md
    assert "### toy: robustness ratio" in md and "### toy: robustness by condition and severity" in md
    ratio_part = md.split("### toy: robustness ratio")[1].split("### toy: robustness by")[0]
    ratio_rows = {line.split("|")[1].strip(): line for line in ratio_part.splitlines() if line.startswith(("| A |", "| B |"))}
    assert f"| {RATIOS['A']:.2f} |" in ratio_rows["A"] and f"| {RATIOS['B']:.2f} |" in ratio_rows["B"]
    assert re.search(r"\| A \| night \| 0\.9 \| 10 \| 50\.0 \|", md)
    figures = {p.name for p in (out / "figures").glob("*robustness*.png")}
    assert figures == {"toy-robustness-curves.png", "toy-robustness-ratio.png", "toy-robustness-m0.png", "toy-robustness-m1.png"}
    assert "toy: robustness of B" in page


def test_no_robustness_section_without_synthetic_pairs(tmp_path):
    run = write_run(tmp_path)
    assert robustness_section(pd.read_parquet(next((run / "results").glob("*.parquet"))), 35.0, 99, 0, "auto") == []


def test_figures_have_a_panel_per_condition_and_a_cell_per_grid_point():
    summary = robustness_summary(toy_results(), n_resamples=99)
    curves = robustness_curves_figure(summary.cells, "toy")
    panels = [ax for ax in curves.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == ["night", "fog"]
    assert all(len(ax.lines) >= 2 for ax in panels)  # both methods on each panel
    fig = method_summary_figure(summary.cells, summary.ratios, "A")
    (grid_ax,) = [ax for ax in fig.axes if ax.get_title().startswith("toy")]
    texts = [t.get_text() for t in grid_ax.texts]
    assert len(texts) == 4 and "50.0%\n×5.0" in texts  # night 0.9: 5 failures of 10, clean 1 of 10
    assert f"ratio {RATIOS['A']:.2f}" in grid_ax.get_title()


def test_ratio_figure_has_a_row_per_method_and_the_ratios_as_labels():
    summary = robustness_summary(toy_results(), n_resamples=99)
    (ax,) = ratio_figure(summary.ratios, methods=["B", "A"]).axes
    assert [t.get_text() for t in ax.get_yticklabels()] == ["B", "A"]
    labels = {t.get_text() for t in ax.texts}
    assert labels == {f"{RATIOS['A']:.2f}", f"{RATIOS['B']:.2f}*"}  # B has no clean failure: smoothed
    assert ax.get_xscale() == "log"


def test_a_long_fused_spec_gets_its_lines_room_in_both_figures():
    summary = robustness_summary(toy_results(), n_resamples=99)
    long = "fuse:members=grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat:template=both,mimic=0|1|1,xfeat_runtime=onnx"
    renamed = {"cells": summary.cells.replace({"method": {"A": long}}), "ratios": summary.ratios.replace({"method": {"A": long}})}
    short_fig, long_fig = ratio_figure(summary.ratios, methods=["B", "A"]), ratio_figure(renamed["ratios"], methods=["B", long])
    assert long_fig.get_size_inches()[1] > short_fig.get_size_inches()[1]  # a taller row for the broken label
    (ax,) = long_fig.axes
    assert ax.get_yticklabels()[1].get_text().replace("\n", "") == long
    curves = robustness_curves_figure(renamed["cells"], "toy")
    (legend,) = curves.legends
    assert {t.get_text().replace("\n", "") for t in legend.get_texts()} == {long, "B"}


def test_ratio_table_marks_smoothed_ratios():
    (table,) = ratio_tables(robustness_summary(toy_results(), ci=False))
    smoothed = dict(zip(table.frame["method"], table.frame["smoothed"], strict=True))
    assert smoothed == {"A": False, "B": True}


def test_the_section_compares_methods_on_the_pairs_they_share():
    results = toy_results()
    cut = results[~((results["method"] == "B") & results["pair_id"].str.startswith(("p3", "p4")))]
    other = toy_results("other")
    sections = robustness_section(pd.concat([cut, other[other["method"] == "A"]]), 35.0, 99, 0, "auto")
    (_, tables) = sections[0]
    toy_cells = next(t for t in tables if t.title == "toy: robustness by condition and severity")
    assert toy_cells.note.startswith("Compared on the 8 pairs (in every cell) that every method was evaluated on, of 10.")
    assert set(toy_cells.frame["N"].astype(int)) == {8}
    other_cells = next(t for t in tables if t.title == "other: robustness by condition and severity")
    assert set(other_cells.frame["N"].astype(int)) == {10} and not other_cells.note.startswith("Compared")  # A alone
    full = robustness_section(results, 35.0, 99, 0, "auto")[0][1]
    assert not any(t.note.startswith("Compared on") for t in full)


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_the_figures_use_the_reports_resampling(toy_run, tmp_path, monkeypatch, jobs):
    # the forked figure worker cannot hand back a list: every call leaves a line in a file instead
    from tralign.reporting import robustness_report

    calls = tmp_path / "calls.txt"
    real = robustness_report.robustness_summary

    def spy(results, threshold, *resampling, **kw):
        with calls.open("a") as f:
            f.write(repr(resampling) + "\n")
        return real(results, threshold, *resampling, **kw)

    monkeypatch.setattr(robustness_report, "robustness_summary", spy)
    out = tmp_path / "out"
    argv = ["report", str(toy_run), "--out", str(out), "--no-match-views", "--resamples", "49", "--seed", "3", "-j", jobs]
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 0, result.output
    # one summary for the section's tables, one for the figures: the same bootstrap
    assert calls.read_text().splitlines() == ["(49, 3, 'auto')"] * 2


def test_the_section_names_a_cell_not_every_method_has():
    # B's fog 0.9 cell is missing (an interrupted grid): every pair is still in some cell of B,
    # so the pair count alone ("the 10 pairs ... of 10") would say nothing was left out
    results = toy_results()
    cut = results[~((results["method"] == "B") & (results["condition"] == "fog(synthetic, s=0.9)"))]
    (_, tables) = robustness_section(cut, 35.0, 99, 0, "auto")[0]
    cells = next(t for t in tables if t.title == "toy: robustness by condition and severity")
    assert cells.note.startswith(
        "Compared on the 10 pairs (in every cell) that every method was evaluated on, of 10. "
        "Left out: the cell fog 0.9, which not every method has."
    )
    assert "fog" not in set(cells.frame.loc[cells.frame["severity"].astype(str) == "0.9", "condition"])
