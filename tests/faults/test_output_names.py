"""Issue 25, items 5, 15, 16 and 17: what tralign writes is named safely and unambiguously.
Markdown escapes HTML, figure files of two data sets never share a name, errors say which
file, and a run folder is never "" (the current folder) or "/"; ``--threads`` is bounded."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from helpers import sample_images, tralign, write_csv

from tralign.datasets import open_dataset
from tralign.errors import ConfigError, TralignError
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.store import RunStore
from tralign.reporting.tables import markdown_table

SCRIPT = "<script>alert(1)</script>"


@pytest.fixture
def hostile_run(tmp_path):
    """A run whose data set, condition and pair names hold HTML."""
    pairs = sample_images(tmp_path / SCRIPT.replace("/", "_"), n=2, scale=0.25)
    rows = [{"map": a, "live": b, "gt": 0, "condition": SCRIPT} for a, b in pairs]
    manifest = write_csv(tmp_path / SCRIPT.replace("/", "_") / "m.csv", rows)
    ds = open_dataset(manifest)
    ds.name = SCRIPT
    evaluate([ds], ["ncc"], tmp_path / "run")
    return tmp_path / "run"


# --- item 5: Markdown escaping -------------------------------------------------------------


def test_markdown_tables_escape_html():
    text = markdown_table(pd.DataFrame({"method": [SCRIPT, "a & b", "[x](javascript:alert(1))"], "mean": [1.0, 2.0, 3.0]}))
    assert "<" not in text and "&lt;script>alert(1)&lt;/script>" in text and "a &amp; b" in text
    assert "\\[x\\](javascript" in text  # no link


def test_summary_markdown_and_tables_md_escape_names(monkeypatch, capsys, hostile_run, tmp_path):
    code, out, _ = tralign(monkeypatch, capsys, "summary", hostile_run, "--format", "markdown", "--by", "condition")
    assert code == 0 and "alert(1)" in out and "<script" not in out
    code, _, err = tralign(monkeypatch, capsys, "report", hostile_run, "-o", tmp_path / "report", "--no-figures")
    assert code == 0, err
    tables = (tmp_path / "report" / "tables.md").read_text()
    assert "alert(1)" in tables and "<script" not in tables


# --- item 15: figure file names ------------------------------------------------------------


def test_figure_names_of_two_data_sets_never_collide():
    from tralign.reporting.views import slug as _slug

    names = ["set<1>", "set_1_", "set 1 ", "a" * 61, "a" * 62, "set_1_-0123456789", "ünï", "x"]
    slugs = [_slug(n) for n in names]
    assert len(set(slugs)) == len(names)
    assert all(s.replace("-", "").replace("_", "").isalnum() and s.isascii() for s in slugs)
    assert _slug("michigan") == "michigan"  # plain names keep their file names


def test_report_draws_each_data_set_into_its_own_figures(tmp_path):
    from tralign.reporting.report import build_report
    from tralign.reporting.views import slug as _slug

    for name in ("set<1>", "set_1_"):
        pairs = sample_images(tmp_path / name.replace("<", "_").replace(">", "_") / "d", n=2, scale=0.25)
        manifest = write_csv(
            tmp_path / name.replace("<", "_").replace(">", "_") / "d" / "m.csv",
            [{"map": a, "live": b, "gt": 0} for a, b in pairs],
        )
        ds = open_dataset(manifest)
        ds.name = name
        evaluate([ds], ["ncc"], tmp_path / "run")
    build_report(tmp_path / "run", tmp_path / "report", jobs=1)
    figures = {p.name for p in (tmp_path / "report" / "figures").glob("*.svg")}
    slug = _slug("set<1>")
    assert slug != "set_1_" and {f"{slug}-box.svg", "set_1_-box.svg"} <= figures  # one box plot per data set


# --- item 16: errors with a path -----------------------------------------------------------


def test_a_full_disk_at_the_lock_file_names_it(tmp_path, monkeypatch):
    import os

    real = os.pwrite

    def full(fd, data, offset):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "pwrite", full)
    store = RunStore(tmp_path / "run")
    with pytest.raises(TralignError, match=r"lock: cannot write results here \(No space left on device\)"):
        with store.locked():
            pass
    monkeypatch.setattr(os, "pwrite", real)
    with store.locked():  # the lock was released: the folder is usable once there is space
        pass


def test_summary_refuses_a_foreign_parquet_part_as_evaluate_does(monkeypatch, capsys, hostile_run):
    bad = RunStore(hostile_run).parts_dir / "part-9-9-foreign.parquet"
    pd.DataFrame({"a": [1, 2], "b": ["x", "y"]}).to_parquet(bad)
    code, _, err = tralign(monkeypatch, capsys, "summary", hostile_run)  # was: silently skipped
    assert code == 2 and "part-9-9-foreign.parquet" in err and "unreadable result part" in err
    with pytest.raises(TralignError, match=r"part-9-9-foreign\.parquet"):
        load_results(hostile_run)


# --- item 17: --threads bound, -o "" and -o / ------------------------------------------------


@pytest.fixture
def never_the_root(monkeypatch):
    """Run these tests safely on code without the fix too: a run folder at the file system's
    root fails the test instead of writing meta.json, lock and results/ into "/"."""
    from tralign.evaluation import store

    real = store.RunStore.__init__

    def guarded(self, run_dir):
        if Path(run_dir).resolve() == Path("/"):
            raise AssertionError("a run would have been written into /")
        real(self, run_dir)

    monkeypatch.setattr(store.RunStore, "__init__", guarded)


@pytest.mark.parametrize("out", ["", "/", "   "])
def test_run_folder_must_be_a_named_folder(monkeypatch, capsys, tmp_path, out, never_the_root):
    pairs = sample_images(tmp_path / "data", n=1, scale=0.25)
    manifest = write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0} for a, b in pairs])
    monkeypatch.chdir(tmp_path / "data")
    code, _, err = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", out, "-q")
    assert code == 2 and "run folder" in err
    assert not (tmp_path / "data" / "meta.json").exists() and not (tmp_path / "data" / "results").exists()


def test_the_library_refuses_the_root_and_an_empty_name(tmp_path, monkeypatch, never_the_root):
    pairs = sample_images(tmp_path / "data", n=1, scale=0.25)
    ds = open_dataset(write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0} for a, b in pairs]))
    monkeypatch.chdir(tmp_path)  # "" is the current folder: a temporary one here
    for out in ("", "/"):
        with pytest.raises(ConfigError, match=r"run folder|root"):
            evaluate([ds], ["ncc"], out)


def test_threads_and_jobs_are_bounded(monkeypatch, capsys, tmp_path):
    from tralign.evaluation.executors import max_workers  # 4 per CPU, at least 16

    pairs = sample_images(tmp_path / "data", n=1, scale=0.25)
    manifest = write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0} for a, b in pairs])
    for option in ("--threads", "--jobs"):
        args = ["evaluate", manifest, "-m", "ncc", "-o", tmp_path / "run", "-q", option, max_workers() + 1]
        code, _, err = tralign(monkeypatch, capsys, *args)
        assert code == 2 and option.lstrip("-") in err and not (tmp_path / "run").exists()
