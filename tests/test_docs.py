"""The docs: a short README, the site builds offline with --strict, tables come from run summaries."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


hooks = _load("tralign_docs_hooks", REPO / "docs" / "hooks.py")
docs_tables = _load("tralign_docs_tables", REPO / "scripts" / "docs_tables.py")

SUMMARY = [
    {
        "dataset": "d",
        "method": "sift",
        "group": "all",
        "n": 10,
        "n_estimated": 9,
        "mean": 12.34,
        "median": 5.0,
        "rmse": 20.0,
        "std": 3.0,
        "fail_rate": 0.25,
        "coverage": 0.9,
        "ms_per_pair": 483.6,
    },
    {
        "dataset": "d",
        "method": "ncc",
        "group": "all",
        "n": 10,
        "n_estimated": 10,
        "mean": 1.0,
        "median": 1.0,
        "rmse": 1.0,
        "std": 0.0,
        "fail_rate": 0.0,
        "coverage": 1.0,
        "ms_per_pair": 9.6,
    },
    {
        "dataset": "d",
        "method": "ncc",
        "group": "night",
        "n": 5,
        "n_estimated": 5,
        "mean": 9.0,
        "median": 9.0,
        "rmse": 9.0,
        "std": 0.0,
        "fail_rate": 0.6,
        "coverage": 1.0,
        "ms_per_pair": 9.6,
    },
]


@pytest.fixture
def docs(tmp_path):
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "a.json").write_text(json.dumps(SUMMARY))
    (tmp_path / "results" / "b.json").write_text(json.dumps(SUMMARY[1:2]))
    return tmp_path


def test_a_table_is_rendered_from_the_summary(docs):
    table = hooks.render("files=results/a.json | columns=n,fail_rate,median,ms_per_pair", docs)
    assert table.splitlines() == [
        "| method | N | fail % (>35 px) | median px | ms/pair |",
        "|---|---:|---:|---:|---:|",
        "| `sift` | 10 | 25.0 | 5.0 | 484 |",
        "| `ncc` | 10 | 0.0 | 1.0 | 10 |",
    ]


def test_several_files_labels_and_missing_methods(docs):
    table = hooks.render("files=results/a.json,results/b.json | names=A,B | rows=ncc=cheap,sift | columns=fail_rate", docs)
    lines = table.splitlines()
    assert lines[0] == "| method | use it for | A fail % (>35 px) | B fail % (>35 px) |"
    assert lines[2] == "| `ncc` | cheap | 0.0 | 0.0 |"
    assert lines[3] == "| `sift` |  | 25.0 | – |"  # not in b.json: shown as missing, never invented
    (docs / "results" / "bench.json").write_text(
        json.dumps({"median_ms_per_pair": {"sift": 400.0, "ncc": 10.0}, "reference": "sift"})
    )
    table = hooks.render("files=results/b.json | rows=ncc,sift | columns=n | bench=results/bench.json", docs).splitlines()
    assert table[0] == "| method | N | benchmark ms/pair | × sift |"
    assert table[2:] == ["| `ncc` | 10 | 10.0 | 0.03 |", "| `sift` | – | 400.0 | 1.00 |"]
    assert "60.0" in hooks.render("files=results/a.json | rows=ncc | group=night | columns=fail_rate", docs)


def test_bad_markers_are_errors(docs):
    for spec, message in (
        ("rows=sift", "needs files"),
        ("files=results/a.json | colums=n", "unknown keys"),
        ("files=results/a.json | columns=speed", "unknown column 'speed'"),
        ("files=results/none.json", "cannot read the run summary"),
    ):
        with pytest.raises(hooks.TableError, match=message):
            hooks.render(spec, docs)


def test_a_bad_or_malformed_marker_names_its_file_and_line(docs, tmp_path, capsys):
    good = "<!-- table: files=results/a.json | columns=n -->\n"
    for line, message in (
        ("<!-- compare-table: files=results/none.json -->", "line 4: .*none.json: not a comparison"),
        ("<!-- table: rows=sift -->", "line 4: table marker 'rows=sift': needs files"),
        ("<!--table: files=results/a.json-->", "line 4: malformed table marker"),
        ("<!-- robustness-table: files=results/r.json | view=ratio", "line 4: malformed robustness-table marker"),
    ):
        text = f"intro\n{good}<!-- /table -->\n{line}\n"
        with pytest.raises(hooks.TableError, match=message):
            hooks.replace_tables(text, docs)
        page = tmp_path / "page.md"
        page.write_text(f"intro\n\n\n{line}\n")  # scripts/docs_tables.py reads the repository's docs/
        assert docs_tables.main(["--check", str(page)]) == 2  # an error, not "out of date" nor a traceback
        assert capsys.readouterr().err.startswith(f"{page}: line 4: ")
    indented = f"    <!-- table: rows=sift -->\n{good}"  # an example in a code block is no marker
    assert hooks.replace_tables(indented, docs).startswith("    <!-- table: rows=sift -->")


def test_markers_are_replaced_up_to_their_own_end_marker(docs):
    text = (
        "<!-- table: files=results/b.json | columns=n -->\nintro\n"
        "<!-- table: files=results/a.json | columns=n -->\nstale\n<!-- /table -->\nafter\n"
    )
    out = hooks.replace_tables(text, docs, keep_end_marker=True)
    assert "stale" not in out and out.endswith("<!-- /table -->\nafter\n") and "intro" in out
    assert out.count("| `ncc` | 10 |") == 2 and hooks.replace_tables(out, docs, keep_end_marker=True) == out


def test_benchmark_tables_come_from_the_benchmark_json(docs):
    result = {
        "benchmark": "parallel",
        "rows": [
            {"variant": "jobs=1", "median_s": 5.0, "same": True, "samples_s": [5.0, 5.25]},
            {"variant": "jobs=2", "median_s": 2.5, "same": False, "samples_s": [2.5]},
        ],
        "machine": {
            "cpu": "CPU",
            "cores": 2,
            "load_average": [1.0, 1.0, 1.0],
            "load_average_after": [2.0, 1.0, 1.0],
            "date": "2026-12-14",
        },
    }
    (docs / "results" / "bench-x.json").write_text(json.dumps(result))
    text = (
        "<!-- bench-table: file=results/bench-x.json | columns=variant,median_s,same,samples_s -->\n"
        "stale\n<!-- /bench-table -->\n"
    )
    out = hooks.replace_tables(text, docs, keep_end_marker=True)
    assert "stale" not in out and "| jobs=1 | 5.00 | yes | 5.00, 5.25 |" in out and "| jobs=2 | 2.50 | no | 2.50 |" in out
    assert "load average 1.0, 1.0, 1.0 before / 2.0, 1.0, 1.0 after" in out
    assert hooks.replace_tables(out, docs, keep_end_marker=True) == out
    with pytest.raises(hooks.TableError, match="no column speed"):
        hooks.render_bench("file=results/bench-x.json | columns=variant,speed", docs)


def test_readme_is_short_and_its_tables_match_the_committed_summaries():
    readme = (REPO / "README.md").read_text()
    assert len(readme.splitlines()) < 200
    for section in (
        "## Two commands",
        "## Choose a method",
        "## Your own images",
        "## In a robot loop",
        "## What tralign does with bad input and faults",
    ):
        assert section in readme
    assert "make demo" in readme and "make test" in readme and "docs/reliability.md" in readme
    assert docs_tables.main(["--check"]) == 0, "README.md tables are stale: run python scripts/docs_tables.py"


def _named_patterns(text: str) -> list[str]:
    """Every ``docs/results/...json`` a page names, as fnmatch patterns: shell loops and braces
    (``fusion-$s.json``, ``x-{a,b}.json``) become wildcards and alternatives."""
    import re

    patterns = []
    for token in re.findall(r"docs/results/([^\s`'\")]+?\.json)", text):
        expanded = [token]
        while any("{" in t for t in expanded):
            nxt = []
            for t in expanded:
                m = re.search(r"\{([^{}]*)\}", t)
                if m is None:
                    nxt.append(t)
                    continue
                nxt += [t[: m.start()] + alt + t[m.end() :] for alt in m.group(1).split(",")]
            expanded = nxt
        patterns += [re.sub(r"\$\{?\w+\}?", "*", t) for t in expanded]
    return patterns


def test_every_result_file_is_named_with_the_command_that_wrote_it():
    import fnmatch

    pages = "".join(p.read_text() for p in (REPO / "docs").glob("*.md")) + (REPO / "README.md").read_text()
    patterns = _named_patterns(pages)
    for result in (REPO / "docs" / "results").glob("*.json"):
        assert any(fnmatch.fnmatch(result.name, pat) for pat in patterns), f"no page names the command that wrote {result.name}"


def test_generated_tables_in_the_pages_match_the_committed_summaries():
    pages = [p for p in (REPO / "docs").glob("*.md") if re.search(r"<!-- /(robustness-)?table -->", p.read_text())]
    assert pages, "no page keeps a generated table"
    assert docs_tables.main(["--check", *map(str, pages)]) == 0, (
        "docs tables are stale: run python scripts/docs_tables.py docs/*.md"
    )


def test_row_specs_in_braces_may_hold_separators(docs):
    rows = [{"dataset": "d", "method": "fuse:members=a|b,weights=1|2", "group": "all", "fail_rate": 0.5, "aurc": 0.0004}]
    (docs / "results" / "c.json").write_text(json.dumps(rows))
    table = hooks.render(
        "files=results/c.json | rows={fuse:members=a|b,weights=1|2 => fuse}=robust | columns=fail_rate,aurc", docs
    )
    assert table.splitlines()[2] == "| `fuse` | robust | 50.0 | 0.04 |"
    table = hooks.render("files=results/c.json | columns=fail_rate", docs)
    assert "`fuse:members=a\\|b,weights=1\\|2`" in table  # the pipe must not end the Markdown cell


@pytest.mark.slow
def test_the_site_builds_offline_with_strict_checks(tmp_path):
    pytest.importorskip("mkdocs", reason="the [docs] extra is not installed")
    pytest.importorskip("material", reason="mkdocs-material (the [docs] extra) is not installed")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(REPO / "src")}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=REPO,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    index = (tmp_path / "site" / "index.html").read_text()
    assert "fonts.googleapis.com" not in index  # theme.font: false
    assert (tmp_path / "site" / "api" / "index.html").read_text().count("doc-object") > 5  # docstrings rendered


def test_comparison_tables_come_from_the_compare_json(docs):
    row = {"dataset": "d", "group": "all", "baseline": "fuse", "method": "fuse [multi-experience]", "n": 330}
    row |= {"fail_baseline": 0.012, "fail_method": 0.003, "fail_diff": -0.009, "fail_diff_lo": -0.015, "fail_diff_hi": -0.003}
    row |= {"median_diff": -0.31, "median_diff_lo": -1.1, "median_diff_hi": -0.2, "ci_clusters": "5 places", "verdict": "fewer"}
    (docs / "results" / "cmp.json").write_text(json.dumps([row]))
    text = hooks.replace_tables("<!-- compare-table: files=results/cmp.json -->\nold\n<!-- /compare-table -->\n", docs)
    lines = text.splitlines()
    assert lines[-1] == "<!-- /compare-table -->" and "old" not in text
    expected = "| d | `fuse` | `fuse [multi-experience]` | 330 | 1.2 | 0.3 | -0.9 [-1.5, -0.3] | -0.3 [-1.1, -0.2] | 5 places |"
    assert expected in text
    with pytest.raises(hooks.TableError):
        hooks.render_compare("files=results/a.json", docs)  # a summary, not a comparison


def _robustness_json(docs, name="r.json"):
    from robustness_helpers import toy_results
    from tralign.evaluation.robustness_summary import robustness_summary, summary_record

    record = summary_record(robustness_summary(toy_results(), n_resamples=99), {"datasets": {"toy": {"pairs": 50}}})
    (docs / "results" / name).write_text(json.dumps(record))


def test_robustness_marker_renders_ratios_cells_and_parameters(docs):
    _robustness_json(docs)
    ratio = hooks.render_robustness("files=results/r.json | view=ratio | methods=B,A", docs).splitlines()
    assert ratio[0].startswith(
        "| set | method | clean fail % | grid fail % | robustness ratio | 95 % CI | ratio night | ratio fog |"
    )
    assert ratio[2].startswith("| toy | `B` | 0.0 | 7.5 | 1.75 (smoothed) | [") and ratio[3].startswith(
        "| toy | `A` | 10.0 | 27.5 | 2.75 | ["
    )
    cells = hooks.render_robustness("files=results/r.json,results/r.json | names=X,Y | view=cells | methods=A | ci=no", docs)
    lines = cells.splitlines()
    assert lines[0] == "| set | method | condition | clean fail % | s = 0.3 fail % | s = 0.9 fail % |"
    assert "| X | `A` | night | 10.0 | 20.0 | 50.0 |" in lines and "| Y | `A` | fog | 10.0 | 10.0 | 30.0 |" in lines
    medians = hooks.render_robustness("files=results/r.json | view=cells | value=median | methods=A", docs)
    assert "| toy | `A` | night | 5.0 [" in medians
    from tralign.images.condition_params import physical_table

    (docs / "results" / "p.json").write_text(json.dumps({"kind": "tralign-condition-parameters", "rows": physical_table()}))
    params = hooks.render_robustness("files=results/p.json | view=parameters", docs)
    assert "| motion-blur | blur length | px | 12 | 21 | 30 |" in params


def test_robustness_marker_is_replaced_in_place_and_rejects_bad_specs(docs):
    _robustness_json(docs)
    text = "x\n<!-- robustness-table: files=results/r.json | view=ratio -->\nold\n<!-- /robustness-table -->\ny\n"
    out = hooks.replace_tables(text, docs, keep_end_marker=True)
    assert "old" not in out and "| toy | `A` |" in out and hooks.replace_tables(out, docs, keep_end_marker=True) == out
    for spec, message in (
        ("view=ratio", "needs files"),
        ("files=results/r.json | view=odd", "view="),
        ("files=results/r.json | value=speed", "value must be"),
        ("files=results/b.json | view=ratio", "not a tralign-robustness file"),
        ("files=results/r.json | colour=red", "expected files"),
    ):
        with pytest.raises(hooks.TableError, match=message):
            hooks.render_robustness(spec, docs)


def test_dead_links_in_the_built_site_are_found(tmp_path):
    site = tmp_path / "site"
    (site / "robot").mkdir(parents=True)
    (site / "api").mkdir()
    (site / "api" / "index.html").write_text("<p>api</p>")
    (site / "robot" / "index.html").write_text(
        '<a href="../results/robot.json">json</a> <a href="../api/">api</a> <a href="#top">top</a>'
        ' <a href="https://example.org/x">out</a> <img src="../figures/gone.png"> <a href="/abs">abs</a>'
    )
    assert hooks.dead_links(site) == ["robot/index.html: ../results/robot.json", "robot/index.html: ../figures/gone.png"]
    assert hooks.on_post_build.__module__ == hooks.__name__ and hooks.log.name.startswith("mkdocs.")  # --strict counts it


def test_a_newcomer_is_told_how_to_reach_tralign_and_the_data():
    readme = (REPO / "README.md").read_text()
    assert ". .venv/bin/activate" in readme and "tralign data get" in readme and "docs/first-hour.md" in readme
    makefile = (REPO / "Makefile").read_text()
    demo = makefile.split("\ndemo:", 1)[1].split("\n\n", 1)[0]
    assert "activate" in demo  # `make demo` ends by saying how to type `tralign`
    nav = (REPO / "mkdocs.yml").read_text()
    assert "first-hour.md" in nav


def test_the_failure_rate_interval_comes_from_a_summary_made_with_ci(docs):
    rows = [{"dataset": "d", "method": "fuse", "group": "all", "fail_rate": 0.006, "fail_rate_lo": 0.0, "fail_rate_hi": 0.015}]
    (docs / "results" / "ci.json").write_text(json.dumps([*rows, {"dataset": "d", "method": "ncc", "group": "all"}]))
    lines = hooks.render("files=results/ci.json | rows=fuse,ncc | columns=fail_rate,fail_rate_ci", docs).splitlines()
    assert lines[0] == "| method | fail % (>35 px) | fail % 95% CI |"
    assert lines[2:] == ["| `fuse` | 0.6 | [0.0, 1.5] |", "| `ncc` | – | – |"]  # no interval: never invented


def test_comparison_rows_are_named_by_file(docs):
    row = {"dataset": "d", "group": "all", "baseline": "fuse", "method": "fuse [multi-experience]", "n": 330, "verdict": "fewer"}
    (docs / "results" / "cmp.json").write_text(json.dumps([row]))
    (docs / "results" / "cmp2.json").write_text(json.dumps([row | {"method": "fuse [sequence]"}]))
    named = hooks.render_compare("files=results/cmp.json,results/cmp2.json | names=Michigan,Stromovka night", docs)
    assert (
        "| Michigan | `fuse` | `fuse [multi-experience]` |" in named
        and "| Stromovka night | `fuse` | `fuse [sequence]` |" in named
    )
    with pytest.raises(hooks.TableError):
        hooks.render_compare("files=results/cmp.json | names=a,b", docs)


def test_the_robustness_page_shows_the_figures_of_every_method_in_its_summaries():
    """The figures are drawn from the committed summaries (docs/figures/make_robustness_figures.py):
    one per method, the curves of each set and the ratios, each on the page."""
    figures = _load("tralign_robustness_figures", REPO / "docs" / "figures" / "make_robustness_figures.py")
    cells, ratios = figures.load()
    page = (REPO / "docs" / "robustness.md").read_text()
    names = [f"robustness-{figures.slug(str(m))}" for m in dict.fromkeys(cells["method"])]
    names += [f"robustness-curves-{stem}" for _, _, stem in figures.SETS] + ["robustness-ratios"]
    assert len(set(cells["method"])) >= 4 and set(ratios["dataset"]) == {name for _, name, _ in figures.SETS}
    for name in names:
        assert (REPO / "docs" / "figures" / f"{name}.png").is_file(), f"{name}.png missing: run {figures.__file__}"
        assert f"](figures/{name}.png)" in page, name


def _quoted_commands(text: str) -> list[str]:
    """Every ``tralign ...`` command a page quotes (fenced, indented or inline code), one per shell command."""
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    blocks = [m.replace("\\\n", " ") for m in re.findall(r"```[^\n]*\n(.*?)```", text, re.S)]
    blocks += re.findall(r"`([^`\n]+)`", prose) + [line for line in prose.splitlines() if line.startswith("    tralign ")]
    commands = []
    for line in "\n".join(blocks).splitlines():
        line = re.sub(r"\s#\s.*$", "", line)
        for part in re.split(r"\s*(?:;|&&|\|\||\||&(?!\w)|>)\s*", line):
            part = re.sub(r"^(?:\(|sh -c '|scripts/netns-run sh -c '|[A-Z_]+=\S+\s+)+", "", part.strip())
            if part.startswith("tralign "):
                commands.append(part)
    return commands


def _command_problems(command: str, root) -> list[str]:
    import shlex

    try:
        tokens = shlex.split(command)[1:]
    except ValueError:  # an unbalanced quote of a shell loop: words are enough here
        tokens = command.split()[1:]
    if not tokens or tokens[0] not in root.commands:
        return []  # prose such as "tralign: the facade", or a bare `tralign --help`
    cmd, path = root, ["tralign"]
    while hasattr(cmd, "commands") and tokens and not tokens[0].startswith("-"):
        name = tokens.pop(0)
        if name not in cmd.commands:
            return [] if not re.match(r"^[a-z][-a-z0-9]*$", name) else [f"{' '.join(path)}: no command {name!r}"]
        cmd, path = cmd.commands[name], [*path, name]
    if hasattr(cmd, "commands") or cmd.context_settings.get("ignore_unknown_options"):
        return []  # a group named alone, or `tralign bench NAME`, which hands its options to a script
    options = {opt: p for p in cmd.params for opt in [*p.opts, *p.secondary_opts]}
    problems, i = [], 0
    while i < len(tokens):
        token = tokens[i]
        if token == "--ros-args":  # ROS parameters follow, not tralign options
            break
        if re.match(r"^-[-a-zA-Z]", token) and token.split("=")[0] != "--help":
            param = options.get(token.split("=")[0])
            if param is None:
                problems.append(f"{' '.join(path)}: no option {token.split('=')[0]}")
            elif not param.is_flag and "=" not in token and i + 1 < len(tokens):
                i += 1
                choices = getattr(getattr(param, "type_descriptor", None), "choices", None) or ()
                if choices and tokens[i] not in choices and not re.match(r"^[$<{A-Z]", tokens[i]):
                    problems.append(f"{' '.join(path)}: {token} {tokens[i]!r} is not one of {list(choices)}")
        i += 1
    return problems


def test_every_command_the_docs_quote_uses_commands_and_options_that_exist():
    """The research pages' commands take CPU hours and are never run by the tests: at least every
    subcommand, option and choice they use must exist (an option renamed in the code shows here)."""
    import typer

    from tralign.cli.main import app

    root = typer.main.get_command(app)
    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    found = {
        f"{page.name}: {problem}: {command[:120]}"
        for page in pages
        for command in _quoted_commands(page.read_text())
        for problem in _command_problems(command, root)
    }
    assert not found, "\n".join(sorted(found))
    assert len([c for p in pages for c in _quoted_commands(p.read_text())]) > 200  # the parser found the commands


def test_the_command_check_finds_an_unknown_option_and_choice():
    import typer

    from tralign.cli.main import app

    root = typer.main.get_command(app)
    text = "```sh\ntralign evaluate DATA -m sift --protocl all-pairs -o runs/x  # typo\n```\n`tralign summary RUN -f yaml`"
    problems = [p for c in _quoted_commands(text) for p in _command_problems(c, root)]
    assert problems == [
        "tralign evaluate: no option --protocl",
        "tralign summary: -f 'yaml' is not one of ['table', 'json', 'csv', 'markdown']",
    ]


#: the pages a newcomer reads first: every Python sample in them must run when pasted
SAMPLE_PAGES = ("README.md", "docs/first-hour.md", "docs/index.md", "docs/api.md", "docs/datasets.md")

#: README's robot loop calls a robot's own functions: the test gives it one that drives along the
#: bundled sample's winter images (10 m apart, as the map's file names say) and a map folder that exists
FAKE_ROBOT = """
import cv2
from tralign.datasets import sample_path

class Robot:
    def __init__(self):
        self.frames, self.k = sorted((sample_path() / "season_01").glob("*.jpg")), -1
        self.steered = []
    def running(self):
        self.k += 1
        return self.k < len(self.frames)
    def odometry_m(self):
        return float(int(self.frames[self.k].stem))
    def camera_frame(self):
        return cv2.imread(str(self.frames[self.k]))
    def steer_right(self, amount):
        self.steered.append(amount)

robot, gain = Robot(), 0.01
"""


def _python_samples() -> list[tuple[str, int, str]]:
    samples = []
    for page in SAMPLE_PAGES:
        blocks = re.findall(r"^```python\n(.*?)^```", (REPO / page).read_text(), re.S | re.M)
        samples += [(page, i, code) for i, code in enumerate(blocks)]
    return samples


def _sample_params() -> list:
    # a sample that evaluates a run (api.md's experiment: 10 pairs, two methods) takes ~7 s on a loaded machine
    return [
        pytest.param(page, i, code, id=f"{page}-{i + 1}", marks=[pytest.mark.slow] if "evaluate(" in code else [])
        for page, i, code in _python_samples()
    ]


@pytest.mark.parametrize(("page", "index", "code"), _sample_params())
def test_the_python_samples_of_the_first_pages_run_as_pasted(page, index, code, tmp_path):
    """Before, api.md's and index.md's first samples stopped on an undefined map_img, and datasets.md's
    read ../shared/data/stromovka, which a clone does not have."""
    if "robot." in code:
        assert '"maps/route1"' in code, "the robot loop's map folder changed: update FAKE_ROBOT's stand-in"
        code = FAKE_ROBOT + code.replace('"maps/route1"', "sample_path()") + "\nassert len(robot.steered) == 10\n"
    for name in ("src", "experiments"):  # api.md's experiment names paths from the repository's root
        (tmp_path / name).symlink_to(REPO / name)
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "TRALIGN_DATA": str(tmp_path / "data"), "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"{page}, Python sample {index + 1}:\n{code}\n{done.stderr[-3000:]}"
    if (tmp_path / "mydata").is_dir():  # first-hour's stand-in for the reader's own images: what step 6 reads
        from tralign.datasets import open_dataset

        mydata = open_dataset(tmp_path / "mydata")
        assert len(mydata) == 10 and not mydata.problems and all(p.gt_shift is not None for p in mydata.pairs)


def test_every_first_page_python_sample_is_found():
    pages = {page for page, _, _ in _python_samples()}
    assert pages == set(SAMPLE_PAGES) and len(_python_samples()) >= 7
