"""Item 8: the command line answers bad options and unusable run folders with one
``error:`` line (exit status 2), never a traceback; disk-full and read-only file systems
are real ones (a small tmpfs) where the platform allows mounting, skipped otherwise."""

from __future__ import annotations

import contextlib
import json
import subprocess
from pathlib import Path

import pytest
from helpers import sample_images, tralign_bounded, write_csv
from helpers import tralign as run_cli

from tralign.evaluation.runner import load_results


@pytest.fixture
def manifest(tmp_path):
    pairs = sample_images(tmp_path / "data", n=3, scale=0.25)
    return write_csv(tmp_path / "data" / "m.csv", [{"map": a, "live": b, "gt": 0} for a, b in pairs])


def tralign(monkeypatch, capsys, *args: object) -> tuple[int, str]:
    code, _, err = run_cli(monkeypatch, capsys, *args)
    return code, err


def test_out_is_a_file(monkeypatch, capsys, manifest, tmp_path):
    (tmp_path / "taken").write_text("x")
    code, err = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", tmp_path / "taken", "-q")
    assert code == 2 and "\nerror: " in f"\n{err}" and "taken" in err


@pytest.mark.parametrize("option", [["--threads", "0"], ["--jobs", "0"], ["--jobs", "-1"]])
def test_non_positive_threads_and_jobs_are_refused(monkeypatch, capsys, manifest, tmp_path, option):
    code, err = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", tmp_path / "run", "-q", *option)
    assert code == 2 and option[0] in err and not (tmp_path / "run").exists()


def test_corrupt_meta_json(monkeypatch, capsys, manifest, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "meta.json").write_text('{"methods": {')
    code, err = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", tmp_path / "run", "-q")
    assert code == 2 and "meta.json" in err and "unreadable run metadata" in err


@pytest.mark.parametrize(
    "command",
    [
        ["summary", "RUN"],
        ["summary", "RUN", "--format", "json"],
        ["report", "RUN"],
        ["compare", "RUN", "-a", "ncc", "-b", "sift"],
        ["calibrate", "RUN", "--method", "ncc", "--out", "CAL"],
        ["nav", "RUN"],
        ["robustness", "summary", "RUN"],
    ],
)
def test_a_run_without_results_is_refused_by_every_reader_alike(monkeypatch, capsys, tmp_path, command):
    """``summary`` printed an empty table (exit status 0) and ``compare`` said the run holds no
    methods, where ``report`` refused the folder of a run stopped before its first pair."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "meta.json").write_text(json.dumps({"datasets": {}, "methods": {"ncc": {}}, "invocations": []}))
    (run / "results").mkdir()
    places = {"RUN": run, "CAL": tmp_path / "cal.json"}
    code, out, err = run_cli(monkeypatch, capsys, *(places.get(word, word) for word in command))
    assert (code, out) == (2, "") and f"error: {run}: the run has no results yet" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"] and sorted(p.name for p in run.iterdir()) == [
        "meta.json",
        "results",
    ]


def test_a_baseline_the_run_lacks_and_a_truncated_result_part_are_error_lines(monkeypatch, capsys, manifest, tmp_path):
    """Probes under RLIMIT_AS (tralign_bounded): compare with a --baseline the run does not hold
    names the run's methods; report on a folder whose result part lost half its bytes names the
    part, and leaves no report behind. Both held before this test; it keeps them so."""
    run = tmp_path / "run"
    assert run_cli(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", run, "-q")[0] == 0
    compared = tralign_bounded("compare", run, "--baseline", "sift", "--method", "ncc")
    assert compared.returncode == 2 and "Traceback" not in compared.stderr
    assert f"{run}: method(s) not in this run: sift; the run has: ncc" in compared.stderr
    (part,) = (run / "results").glob("part-*.parquet")
    part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    reported = tralign_bounded("report", run, "--no-figures")
    assert reported.returncode == 2 and "Traceback" not in reported.stderr
    assert f"error: {part}: unreadable result part" in reported.stderr and not (run / "report").exists()


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("sift:n_features=abc", "parameter n_features must be an integer, not 'abc'"),
        ("sift:ratio=abc", "parameter ratio must be a number or none"),
        ("star-brif", "did you mean star-brief"),
        ("sift+skyy", "did you mean sky"),
    ],
)
def test_bad_method_specs(monkeypatch, capsys, manifest, tmp_path, spec, message):
    code, err = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", spec, "-o", tmp_path / "run", "-q")
    assert code == 2 and message in err


def test_unknown_loader_suggests_the_closest(monkeypatch, capsys, manifest):
    # The CLI's --loader is a typed choice: click names the bad value and lists the valid ones.
    code, err = tralign(monkeypatch, capsys, "evaluate", manifest, "--loader", "manifets", "-m", "ncc", "-o", "unused", "-q")
    flat = " ".join(err.replace("│", " ").split())
    assert code == 2 and "'manifets' is not one of" in flat and "'manifest'" in flat
    # Through the Python API the registry suggests the closest name.
    from tralign.datasets import LOADERS
    from tralign.errors import ConfigError

    with pytest.raises(ConfigError, match="did you mean manifest"):
        LOADERS.get("manifets")


@contextlib.contextmanager
def small_filesystem(path: Path, size: str):
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({mounted.stderr.decode().strip() or 'not root'})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _leftovers(run: Path) -> list[str]:
    return [p.name for p in run.rglob(".*.tmp")]


def test_disk_full_is_an_error_line_and_leaves_no_temporary_files(monkeypatch, capsys, manifest, tmp_path):
    with small_filesystem(tmp_path / "small", "1m") as fs:
        _fill(fs)
        code, err = tralign(
            monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", fs / "run", "-q", "--flush-seconds", "0"
        )
        assert code == 2 and "No space left on device" in err
        assert _leftovers(fs / "run") == [] if (fs / "run").exists() else True
        (fs / "ballast").unlink()
        code, err = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", fs / "run", "-q")
        assert code == 0 and len(load_results(fs / "run")) == 3


def test_read_only_run_folder_is_refused_before_any_work(monkeypatch, capsys, manifest, tmp_path):
    with small_filesystem(tmp_path / "ro", "4m") as fs:
        code, _ = tralign(monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-o", fs / "run", "-q")
        assert code == 0
        remount = subprocess.run(["mount", "-o", "remount,ro", str(fs)], capture_output=True)
        if remount.returncode != 0:
            pytest.skip(f"cannot remount read-only: {remount.stderr.decode().strip()}")
        code, err = tralign(
            monkeypatch, capsys, "evaluate", manifest, "-m", "ncc", "-m", "phase-correlation", "-o", fs / "run", "-q"
        )
        assert code == 2 and "\nerror: " in f"\n{err}" and "run" in err
        assert json.loads((fs / "run" / "meta.json").read_text())["methods"].keys() == {"ncc"}


def _fill(fs: Path) -> None:
    with contextlib.suppress(OSError), (fs / "ballast").open("ab") as f:
        while True:
            f.write(b"\0" * 4096)
            f.flush()


def test_disk_full_mid_run_keeps_the_saved_parts_and_no_partial_file(manifest, tmp_path):
    from tralign.datasets import open_dataset
    from tralign.errors import TralignError
    from tralign.evaluation.runner import evaluate

    with small_filesystem(tmp_path / "small", "2m") as fs:

        def fill_after_first(done: int, total: int, what: str) -> None:
            if done == 1:
                _fill(fs)

        with pytest.raises(TralignError, match="No space left on device"):
            evaluate([open_dataset(manifest)], ["ncc"], fs / "run", flush_seconds=0, progress=fill_after_first)
        assert _leftovers(fs / "run") == [] and len(load_results(fs / "run")) == 1
        (fs / "ballast").unlink()
        resumed = evaluate([open_dataset(manifest)], ["ncc"], fs / "run")
        assert resumed.skipped == 1 and len(load_results(fs / "run")) == 3


def test_parameter_values_take_the_declared_type():
    from tralign.errors import ConfigError
    from tralign.methods import make_method

    config = make_method("sift:n_features=1e3,max_dy=50,upright=1").config()
    assert (config["n_features"], type(config["n_features"])) == (1000, int)
    assert (config["max_dy"], type(config["max_dy"])) == (50.0, float) and config["upright"] is True
    for spec, message in (
        ("sift:n_features=12.5", "n_features must be an integer"),
        ("ncc:strip_width=inf", "finite"),
        ("phase-correlation:window=maybe", "window must be true or false"),
    ):
        with pytest.raises(ConfigError, match=message):
            make_method(spec)
