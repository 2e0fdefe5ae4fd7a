"""The report: tables in HTML/Markdown/LaTeX, escaping, embedded figures, and the CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from test_stats import results_frame
from tralign.cli.main import app
from tralign.datasets import open_dataset, sample_path
from tralign.errors import ConfigError
from tralign.evaluation.runner import evaluate
from tralign.evaluation.store import RunStore
from tralign.reporting import report
from tralign.reporting.stats_tables import summary_tables
from tralign.reporting.tables import latex_escape

EVIL = '<script>alert("x")</script>&amp $\\bad_1$'  # unescaped, "$\bad$" would crash matplotlib's mathtext


def write_run(tmp_path, n=24):
    rng = np.random.default_rng(5)
    rows = []
    for method, scale in (("ref", 30.0), (EVIL, 10.0), ("third", 20.0)):
        for i in range(n):
            e = float(rng.exponential(scale))
            rows.append(
                {
                    "dataset": "set<1>",
                    "method": method,
                    "pair_id": f"p{i}",
                    "position": i % 6,
                    "sequence": f"t{i // 6}",
                    "condition": ["day", "night", "transition"][i % 3],
                    "tags": "uncertain;<b>bold</b>" if i % 4 == 0 else "",
                    "abs_error": e,
                    "estimate": e,
                    "gt": 0.0,
                    "status": "ok",
                    "runtime_ms": 5.0,
                }
            )
    run = tmp_path / "run"
    store = RunStore(run)
    store.append(results_frame(rows).to_dict(orient="records"))
    store.write_meta(
        {
            "created": "2026-01-01T00:00:00+00:00",
            "datasets": {
                "set<1>": {
                    "root": "/data/<root>",
                    "loader": "manifest",
                    "options": {},
                    "pairs": n,
                    "sha256": "abc123",
                    "problems": ["line 3: <bad>"],
                }
            },
            "invocations": [
                {
                    "command": "tralign evaluate --method '<script>'",
                    "git_commit": "deadbeef",
                    "versions": {"numpy": "2"},
                    "started": "2026-01-01",
                    "threads": 1,
                    "host": "h",
                }
            ],
            "methods": {},
        }
    )
    return run


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A synthetic run with hostile names, reported once through the CLI."""
    tmp = tmp_path_factory.mktemp("rep")
    run = write_run(tmp)
    res = CliRunner().invoke(app, ["report", str(run), "--out", str(tmp / "out"), "--no-match-views"])
    assert res.exit_code == 0, res.output
    return run, tmp / "out"


def test_report_escapes_user_strings_and_embeds_figures(built):
    _, out = built
    page = (out / "index.html").read_text()
    assert "<script>alert" not in page and "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt;&amp;amp" in page
    assert "<b>bold</b>" not in page and "&lt;b&gt;bold&lt;/b&gt;" in page
    assert "/data/&lt;root&gt;" in page and "deadbeef" in page and "abc123" in page
    assert page.count("<script>") == 1  # only the page's own sorting script
    # four figures per data set, each embedded and saved as PNG and SVG
    assert len(re.findall(r'src="data:image/png;base64,[A-Za-z0-9+/=]{1000,}"', page)) == 4
    assert len(list((out / "figures").glob("*.svg"))) == 4
    for heading in (
        "Summary",
        "Thesis layout by condition",
        "Breakdowns",
        "Distribution shape",
        "Paired tests",
        "Consecutive failures",
        "Run metadata",
    ):
        assert f">{heading}</h2>" in page


def test_report_says_what_the_run_shows_first(built):
    _, out = built
    page = (out / "index.html").read_text()
    shows = page.index(">What this run shows</h2>")
    assert shows < page.index(">Summary</h2>") and shows < page.index("<ul>")
    paragraph = page[shows : page.index("</section>", shows)]
    assert "set&lt;1&gt;: 24 pairs, 3 methods." in paragraph and "fewest failures" in paragraph and "<script>" not in paragraph
    assert "ci_clusters" not in page  # the resampled clusters are said in the table's note, not as a raw column
    assert (out / "tables.md").read_text().split("\n")[2] == "## What this run shows"


def test_report_tables_markdown_and_latex(built):
    _, out = built
    md = (out / "tables.md").read_text()
    tex = (out / "tables.tex").read_text()
    assert "| method | N | est. | mean px |" in md
    # default comparison: the best method by mean (the EVIL one, scale 10) against each other one
    paired = md.split("paired comparison")[1]
    assert paired.count("| all |") == 2
    assert r"\textless{}script\textgreater{}" in tex and "<script>" not in tex and r"\&amp \$\textbackslash{}bad\_1\$" in tex
    assert tex.count(r"\begin{tabular}") == tex.count(r"\end{tabular}") > 5


def test_report_numbers_match_summary(built):
    run, _ = built
    from tralign.evaluation.metrics import summarize
    from tralign.evaluation.runner import load_results

    summary = summarize(load_results(run)).set_index("method")
    (table,) = summary_tables(load_results(run), None, 35.0)
    shown = table.frame.set_index("method")
    assert shown.loc["ref", "mean px"] == summary.loc["ref", "mean"]
    assert table.cell("mean px", shown.loc["ref", "mean px"]) == f"{summary.loc['ref', 'mean']:.1f}"


def test_latex_escape():
    assert latex_escape("a_b & 50% $x$ #1 {y} ~ ^ \\") == (
        r"a\_b \& 50\% \$x\$ \#1 \{y\} \textasciitilde{} \textasciicircum{} \textbackslash{}"
    )


@pytest.fixture(scope="module")
def sample_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("sample") / "run"
    evaluate([open_dataset(sample_path())], ["orb", "ncc"], run, command="test")
    return run


@pytest.fixture(scope="module")
def sample_report(sample_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("samplerep")
    return report.build_report(sample_run, out)


@pytest.mark.slow
def test_report_match_view_and_similarity_curve_on_sample(sample_report):
    figs = {p.name for p in (sample_report.parent / "figures").glob("*.png")}
    # orb is the only feature matcher: its match views; ncc (method 1) sets Estimate.curve
    assert {"stromovka-match-0.png", "stromovka-m1-curve.png"} <= figs and "stromovka-m0-curve.png" not in figs
    page = sample_report.read_text()
    assert page.count("Stored estimate") == len([f for f in figs if "-match-" in f])
    assert "curve transforms unavailable" not in page  # tralign.methods.peaks is there: transforms drawn


def test_cli_compare_json(sample_run):
    runner = CliRunner()
    res = runner.invoke(app, ["compare", str(sample_run), "--baseline", "orb", "--method", "ncc", "--format", "json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)
    assert rows and all({"n", "w", "p", "group", "dataset"} <= set(r) for r in rows)
    first = rows[0]
    assert first["group"] == "all" and first["n"] + first["only_baseline"] + first["only_method"] + first["neither"] == 10
    flipped = json.loads(
        runner.invoke(
            app,
            ["compare", str(sample_run), "--baseline", "orb", "--method", "ncc", "--alternative", "method-larger", "-f", "json"],
        ).stdout
    )
    assert first["p"] is not None and first["p"] != flipped[0]["p"]
    table = runner.invoke(app, ["compare", str(sample_run), "--baseline", "orb", "--method", "ncc"])
    assert table.exit_code == 0 and "stromovka" in table.stdout
    bad = runner.invoke(app, ["compare", str(sample_run), "--baseline", "orb", "--method", "nope"])
    assert bad.exit_code != 0


def test_cli_compare_shows_families_intervals_and_verdict(sample_run):
    runner = CliRunner()
    rows = json.loads(
        runner.invoke(
            app, ["compare", str(sample_run), "-a", "orb", "-b", "ncc", "--by", "none", "--resamples", "199", "-f", "json"]
        ).stdout
    )
    (row,) = rows
    assert row["family"] == "stromovka: all pairs" and row["p_holm"] == pytest.approx(row["p"])
    assert row["ci_clusters"] == "10 places" and row["verdict"]
    assert row["median_diff_lo"] <= row["median_diff"] <= row["median_diff_hi"]
    md = runner.invoke(app, ["compare", str(sample_run), "-a", "orb", "-b", "ncc", "--resamples", "199", "-f", "markdown"]).stdout
    assert "| family |" in md and "p (Holm)" in md and "median d 95% CI" in md and "Holm correction within each family" in md


def _abstainer_run(tmp_path):
    """'picky' answers 6 of 30 pairs with 2 px errors; 'solid' answers all with 10-20 px."""
    rng = np.random.default_rng(1)
    rows = []
    for i in range(30):
        e = 2.0 if i < 6 else None
        rows.append(
            {
                "dataset": "d",
                "method": "picky",
                "pair_id": f"p{i}",
                "position": i,
                "abs_error": e,
                "estimate": e,
                "status": "ok" if e is not None else "no-estimate",
            }
        )
        e2 = float(rng.uniform(10, 20))
        rows.append({"dataset": "d", "method": "solid", "pair_id": f"p{i}", "position": i, "abs_error": e2, "estimate": e2})
        rows.append(
            {"dataset": "d", "method": "third", "pair_id": f"p{i}", "position": i, "abs_error": e2 + 5, "estimate": e2 + 5}
        )
    run = tmp_path / "abstain"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    RunStore(run).write_meta({"datasets": {}, "invocations": [], "methods": {}})
    return run


def test_report_ranks_by_failures_and_takes_a_named_baseline(tmp_path):
    run = _abstainer_run(tmp_path)
    report.build_report(run, tmp_path / "r1", match_views=False, n_resamples=99, by=())
    md = (tmp_path / "r1" / "tables.md").read_text()
    summary = md.split("### d: summary")[1]
    first = next(line for line in summary.splitlines() if line.startswith("| 1 |"))
    assert "| solid |" in first  # not picky, whose mean error is lowest
    assert "Rank: methods are ranked by failure rate" in md
    paired = md.split("paired comparison")[1]
    assert "| solid | picky |" in paired and "| solid | third |" in paired
    report.build_report(run, tmp_path / "r2", baselines=["third"], match_views=False, n_resamples=99, by=())
    paired = (tmp_path / "r2" / "tables.md").read_text().split("paired comparison")[1]
    assert "| third | solid |" in paired and "| third | picky |" in paired


def test_report_method_without_baseline_narrows_the_tests(tmp_path):
    """--method without --baseline: the best-ranked method against those named only (they were
    ignored: every other method was tested), and a name the run lacks is an error."""
    run = _abstainer_run(tmp_path)
    report.build_report(run, tmp_path / "r", methods=["third"], figures_too=False, n_resamples=99, by=())
    paired = (tmp_path / "r" / "tables.md").read_text().split("paired comparison")[1]
    assert "vs third)" in paired and "| solid | third |" in paired and "| solid | picky |" not in paired
    with pytest.raises(ConfigError, match="not in this run: nope"):
        report.build_report(run, tmp_path / "r2", methods=["nope"], figures_too=False, n_resamples=99, by=())


def test_report_progress_reaches_its_total(tmp_path):
    run = _abstainer_run(tmp_path)
    seen = []
    report.build_report(
        run, tmp_path / "r", match_views=False, n_resamples=99, by=(), progress=lambda d, t, w: seen.append((d, t))
    )
    assert [d for d, _ in seen] == list(range(1, len(seen) + 1))
    assert {t for _, t in seen} == {len(seen)}  # the bar ends full, never beyond


def test_the_page_template_ships_as_package_data():
    import fnmatch
    import tomllib
    from pathlib import Path

    root = Path(report.__file__).resolve().parents[1]
    template = root / "reporting" / "templates" / "report.html.j2"
    assert template.is_file()
    pyproject = tomllib.loads((root.parents[1] / "pyproject.toml").read_text())
    patterns = pyproject["tool"]["setuptools"]["package-data"]["tralign"]
    assert any(fnmatch.fnmatch(str(template.relative_to(root)), p) for p in patterns)


def _confident_run(tmp_path):
    """Two data sets of 3 methods with confidences: all five figures of each get drawn."""
    rng = np.random.default_rng(3)
    rows = []
    for dataset in ("a", "b"):
        for method, scale in (("one", 5.0), ("two", 25.0), ("three", 60.0)):
            for i in range(40):
                e = float(rng.exponential(scale))
                rows.append(
                    {
                        "dataset": dataset,
                        "method": method,
                        "pair_id": f"p{i}",
                        "position": i % 10,
                        "sequence": f"t{i // 10}",
                        "condition": ["day", "night"][i % 2],
                        "abs_error": e,
                        "estimate": e,
                        "confidence": float(np.exp(-e / 30)),
                        "status": "ok",
                    }
                )
    run = tmp_path / "confident"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    RunStore(run).write_meta({"datasets": {}, "invocations": [], "methods": {}})
    return run


def _files(out):
    """Every file of a report by path, the page without its time of writing."""
    found = {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    found["index.html"] = re.sub(rb"Generated [0-9T:+-]+\.", b"Generated (time).", found["index.html"])
    return found


def test_report_rerun_deletes_its_stale_figures_but_not_the_users_files(tmp_path, monkeypatch):
    run = _abstainer_run(tmp_path)
    out = tmp_path / "r"
    drawn = ["a-threshold", "a-cdf", "b-threshold"]

    def fake_figures(results, datasets, fig_dir, threshold, step, resampling=None):
        for stem in drawn:
            for fmt in ("png", "svg"):
                (fig_dir / f"{stem}.{fmt}").write_bytes(b"\x89PNG")
        return [("a", [report.FigureItem(s, s) for s in drawn])], []

    monkeypatch.setattr(report, "dataset_figures", fake_figures)
    monkeypatch.setattr(report, "render_html", lambda content, out, tables: "<html></html>")
    report.build_report(run, out, match_views=False, n_resamples=9, by=(), jobs=1)
    figures = out / "figures"
    (figures / "mine.png").write_bytes(b"the user's")
    assert {p.name for p in figures.glob("*.png")} == {"a-threshold.png", "a-cdf.png", "b-threshold.png", "mine.png"}
    drawn = ["a-threshold"]  # a data set gone from the run, a figure not drawn this time
    report.build_report(run, out, match_views=False, n_resamples=9, by=(), jobs=1)
    assert sorted(p.name for p in figures.iterdir() if not p.name.startswith(".")) == [
        "a-threshold.png",
        "a-threshold.svg",
        "mine.png",
    ]
    report.build_report(run, out, figures_too=False, n_resamples=9, by=(), jobs=1)
    assert sorted(p.name for p in figures.iterdir() if not p.name.startswith(".")) == ["mine.png"]


def test_report_of_a_run_without_ground_truth(tmp_path):
    # frames imported from a bag have no ground truth: nothing is scored, and the report said
    # KeyError: 'dataset' (the consecutive-failure table of no rows) instead of being written
    rows = [
        {"method": m, "pair_id": f"p{i}", "position": i, "gt": None, "estimate": 3.0, "abs_error": None}
        for m in ("a", "b")
        for i in range(4)
    ]
    run = tmp_path / "nogt"
    RunStore(run).append(results_frame(rows).to_dict(orient="records"))
    RunStore(run).write_meta({"datasets": {}, "invocations": [], "methods": {}})
    report.build_report(run, tmp_path / "r", figures_too=False, n_resamples=9, jobs=1)
    md = (tmp_path / "r" / "tables.md").read_text()
    assert "### d: summary" in md and "consecutive failures" not in md


def test_the_summary_note_says_what_its_intervals_resampled(tmp_path):
    run = _abstainer_run(tmp_path)
    from tralign.evaluation.store import load_results

    results = load_results(run)
    notes = {}
    for cluster in ("auto", "none", "condition"):
        (table,) = summary_tables(results, None, 35.0, ci=True, n_resamples=9, cluster=cluster)
        notes[cluster] = table.note
    assert "resampling 30 places: the pairs of a place are resampled together" in notes["auto"]
    # before: "resampling 30 pairs: the pairs of a place are resampled together, since ..."
    assert "resampling 30 pairs: each pair on its own, as if the pairs were independent." in notes["none"]
    assert (
        "resampling 1 conditions: the pairs of a condition are resampled together; a single one gives no" in (notes["condition"])
    )
    assert "place" not in notes["none"] + notes["condition"]


def test_a_group_called_all_has_its_row_and_is_told_apart_from_the_overall_row():
    # summary_tables dropped every group == "all" row (the condition with the overall row), so a run of
    # conditions "all" and "day" lost its by-condition table; the shape table showed two rows "all"
    from tralign.reporting.stats_tables import distribution_tables, thesis_tables

    rows = []
    for i in range(12):
        condition = "all" if i % 3 else "day"
        rows.append({"method": "m", "pair_id": f"p{i}", "position": i, "condition": condition, "abs_error": float(i)})
    results = results_frame(rows)
    (table,) = summary_tables(results, "condition", 35.0)
    shown = table.frame.set_index("condition")
    assert sorted(shown.index) == ["all (condition)", "day"]
    assert shown.loc["all (condition)", "N"] == 8 and shown.loc["day", "N"] == 4
    (shape,) = distribution_tables(results, "condition")
    assert shape.frame["group"].tolist() == ["all", "all (condition)", "day"]
    assert shape.frame["est."].tolist() == [12, 8, 4]
    (thesis,) = thesis_tables(results, "condition", 35.0)
    assert list(thesis.frame.columns) == ["method", "statistic", "all (condition)", "day", "All"]
