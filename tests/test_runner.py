"""The runner: per-pair results, feature reuse, bad input kept apart, and resuming."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import weakref
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.datasets.synthetic import known_shift_pairs
from tralign.evaluation.metrics import summarize
from tralign.evaluation.options import BLOCK_PAIRS
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.store import RunStore
from tralign.methods import make_method
from tralign.types import Pair


def _sample_copy(tmp_path: Path) -> Path:
    dest = tmp_path / "sample"
    shutil.copytree(sample_path(), dest)
    return dest


def test_results_have_every_column_and_reuse_features(tmp_path, monkeypatch):
    ds = open_dataset(sample_path())
    calls = []
    aligner_cls = type(make_method("orb"))
    original = aligner_cls.prepare
    monkeypatch.setattr(aligner_cls, "prepare", lambda self, img: calls.append(1) or original(self, img))
    # Two protocols over the same images: each image is still prepared only once.
    twice = open_dataset(sample_path(), name="again")
    evaluate([ds, twice], ["orb"], tmp_path / "run", flush_seconds=0)
    assert len(calls) == 20
    frame = load_results(tmp_path / "run")
    assert len(frame) == 20 and set(frame["status"]) <= {"ok", "no-estimate"}
    row = frame.iloc[0]
    for column in (
        "pair_id",
        "dataset",
        "method",
        "condition",
        "sequence",
        "position",
        "gt",
        "estimate",
        "abs_error",
        "status",
        "matches",
        "inliers",
        "runtime_ms",
    ):
        assert column in frame.columns
    assert row["runtime_ms"] >= row["compare_ms"]
    ok = frame[frame["status"] == "ok"]
    assert (ok["abs_error"] - (ok["estimate"] - ok["gt"]).abs()).abs().max() < 1e-9
    meta = RunStore(tmp_path / "run").read_meta()
    assert "orb" in meta["methods"] and meta["datasets"]["stromovka"]["sha256"]
    assert meta["invocations"][0]["versions"]["numpy"]


def test_rerun_skips_finished_pairs(tmp_path):
    ds = open_dataset(sample_path())
    evaluate([ds], ["phase-correlation"], tmp_path / "run")
    report = evaluate([ds], ["phase-correlation", "ncc"], tmp_path / "run")
    assert report.skipped == 10 and report.attempted == 10
    assert len(load_results(tmp_path / "run")) == 20


def test_corrupt_image_is_reported_and_the_rest_go_on(tmp_path):
    root = _sample_copy(tmp_path)
    (root / "season_01" / "000000030.jpg").write_bytes(b"broken")
    report = evaluate([open_dataset(root)], ["ncc"], tmp_path / "run")
    assert len(report.errors) == 1 and "000000030.jpg" in report.errors[0]
    frame = load_results(tmp_path / "run")
    assert (frame["status"] == "error").sum() == 1 and (frame["status"] != "error").sum() == 9
    summary = summarize(frame)
    assert summary.loc[0, "n"] == 9 and summary.loc[0, "n_input_errors"] == 1
    # Fixed input is retried on the next run; finished pairs are not.
    shutil.copy(sample_path() / "season_01" / "000000030.jpg", root / "season_01" / "000000030.jpg")
    again = evaluate([open_dataset(root)], ["ncc"], tmp_path / "run")
    assert again.attempted == 1 and again.skipped == 9
    assert (load_results(tmp_path / "run")["status"] == "error").sum() == 0


def test_interrupt_keeps_results_and_resumes(tmp_path):
    ds = open_dataset(sample_path())

    def stop_after_four(done: int, total: int, what: str) -> None:
        if done == 4:
            raise KeyboardInterrupt

    report = evaluate([ds], ["ncc"], tmp_path / "run", progress=stop_after_four)
    assert report.interrupted and len(load_results(tmp_path / "run")) == 4
    resumed = evaluate([ds], ["ncc"], tmp_path / "run")
    assert resumed.skipped == 4 and resumed.attempted == 6
    assert len(load_results(tmp_path / "run")) == 10


@pytest.mark.slow  # two CLI processes each
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_killed_cli_run_resumes(tmp_path, sig):
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "tralign.cli.main",
        "evaluate",
        str(sample_path()),
        "--method",
        "orb",
        "--out",
        str(out),
        "-q",
        "--flush-seconds",
        "0",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "OMP_NUM_THREADS": "1"})
    parts_dir = RunStore(out).parts_dir
    deadline = time.time() + 120
    # Wait until the first results are on disk, then interrupt mid-run.
    while proc.poll() is None and time.time() < deadline and not list(parts_dir.glob("part-*.parquet")):
        time.sleep(0.1)
    proc.send_signal(sig)
    proc.communicate(timeout=60)
    partial = len(load_results(out))
    assert partial >= 1
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    frame = load_results(out)
    assert len(frame) == 10 and frame["pair_id"].is_unique
    if partial < 10:
        assert f"skipped {partial} evaluations" in done.stderr.replace("\n", " ")


def test_changed_method_config_is_refused(tmp_path):
    from tralign.errors import ConfigError

    ds = open_dataset(sample_path())
    evaluate([ds], ["ncc"], tmp_path / "run")
    meta = RunStore(tmp_path / "run").read_meta()
    meta["methods"]["ncc"]["strip_width"] = 0.3
    RunStore(tmp_path / "run").write_meta(meta)
    with pytest.raises(ConfigError, match="different configuration"):
        evaluate([ds], ["ncc"], tmp_path / "run")


@pytest.mark.slow  # starts worker processes
def test_parallel_run_gives_the_serial_results(tmp_path):
    ds = open_dataset(sample_path())
    evaluate([ds], ["orb", "ncc"], tmp_path / "serial")
    report = evaluate([ds], ["orb", "ncc"], tmp_path / "parallel", jobs=2)
    assert report.attempted == 20 and not report.interrupted
    key = ["method", "pair_id"]
    serial = load_results(tmp_path / "serial").sort_values(key).reset_index(drop=True)
    parallel = load_results(tmp_path / "parallel").sort_values(key).reset_index(drop=True)
    assert serial[[*key, "estimate", "status", "matches", "inliers"]].equals(
        parallel[[*key, "estimate", "status", "matches", "inliers"]]
    )
    assert RunStore(tmp_path / "parallel").read_meta()["invocations"][0]["jobs"] == 2


@pytest.mark.slow  # starts worker processes
def test_parallel_run_interrupted_keeps_results_and_resumes(tmp_path):
    ds = open_dataset(sample_path())

    def stop_after_three(done: int, total: int, what: str) -> None:
        if done == 3:
            raise KeyboardInterrupt

    report = evaluate([ds], ["ncc"], tmp_path / "run", progress=stop_after_three, jobs=2)
    assert report.interrupted and len(load_results(tmp_path / "run")) == 3
    resumed = evaluate([ds], ["ncc"], tmp_path / "run", jobs=2)
    assert resumed.skipped == 3 and resumed.attempted == 7
    assert load_results(tmp_path / "run")["pair_id"].is_unique


def test_an_opencv_only_run_does_not_import_torch(tmp_path):
    script = (
        "import sys\n"
        "from tralign.datasets import open_dataset, sample_path\n"
        "from tralign.evaluation.runner import evaluate\n"
        f"evaluate([open_dataset(sample_path())], ['star-brief'], {str(tmp_path / 'run')!r})\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env={**os.environ})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "False"


class _CountedPair(Pair):
    __slots__ = ("__weakref__",)


class _CountedPairs(Sequence):
    """Pairs made when read, each one tracked while anything holds it."""

    def __init__(self, pairs):
        self.pairs, self.alive = pairs, weakref.WeakSet()

    def __len__(self):
        return len(self.pairs)

    def __getitem__(self, i):
        p = self.pairs[i]
        made = _CountedPair(p.id, p.map_image, p.live_image, p.gt_shift, p.condition, p.sequence, p.position, p.tags)
        self.alive.add(made)
        return made


def test_a_run_holds_a_few_blocks_of_a_generated_data_set_not_all_its_pairs(tmp_path):
    images = sorted((sample_path()).rglob("*.jpg"))
    # 400 pairs: three times the most a lazy run may hold (4 blocks of BLOCK_PAIRS = 32)
    ds = known_shift_pairs(images, crop_width=0.4, pairs_per_image=20, name="lazy")
    counted = _CountedPairs(ds.pairs)
    held: list[int] = []
    report = evaluate(
        [replace(ds, pairs=counted)],
        ["phase-correlation"],
        tmp_path / "lazy",
        progress=lambda done, total, what: held.append(len(counted.alive)),
    )
    assert report.attempted == len(ds) == 400
    assert max(held) <= 4 * BLOCK_PAIRS < len(ds), max(held)  # a list of pairs would hold all 400
    listed = evaluate([replace(ds, pairs=list(ds.pairs))], ["phase-correlation"], tmp_path / "listed")
    assert listed.attempted == 400
    columns = ["pair_id", "estimate", "status", "gt"]
    lazy = load_results(tmp_path / "lazy").sort_values("pair_id")[columns].reset_index(drop=True)
    assert lazy.equals(load_results(tmp_path / "listed").sort_values("pair_id")[columns].reset_index(drop=True))


@pytest.mark.skipif(shutil.which("git") is None, reason="git not installed")
def test_the_commit_is_dirty_only_when_tracked_files_changed(tmp_path):
    from tralign.evaluation.meta import git_commit

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    git("add", "code.py")
    git("-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-qm", "one")
    clean = git_commit(tmp_path)
    assert clean is not None and len(clean) == 40
    (tmp_path / "mydata").mkdir()
    (tmp_path / "mydata" / "pairs.csv").write_text("map,live,gt\n")  # a user's data beside the code
    assert git_commit(tmp_path) == clean
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_commit(tmp_path) == clean + "-dirty"


def test_one_data_set_or_one_spec_is_taken_as_one_and_other_arguments_are_refused(tmp_path):
    # evaluate(ds, ...) failed with "'Pair' object has no attribute 'duplicate_ids'" (a Dataset
    # iterates its pairs) and evaluate([ds], "ncc", ...) with "unknown method 'n'"
    from tralign.errors import ConfigError

    ds = open_dataset(sample_path())
    report = evaluate(ds, "ncc", tmp_path / "one")
    assert report.attempted == len(ds) and set(load_results(tmp_path / "one")["method"]) == {"ncc"}
    with pytest.raises(ConfigError, match="method specs as strings"):
        evaluate([ds], [make_method("ncc")], tmp_path / "bad")
    with pytest.raises(ConfigError, match="takes data sets"):
        evaluate([sample_path()], ["ncc"], tmp_path / "bad")
    assert not (tmp_path / "bad").exists()


def test_rows_are_written_while_the_next_images_are_prepared_not_only_when_the_next_row_comes(tmp_path):
    # kill -9 during a block's image preparations lost the rows of the block before, finished
    # long before: the buffer was written only when the next row came
    images = sorted(sample_path().rglob("*.jpg"))[:2]
    ds = known_shift_pairs(images, crop_width=0.3, pairs_per_image=4, name="slow")
    ncc = make_method("ncc")
    prepare, finished, on_disk = ncc.prepare, [], []

    def slow_after_the_first_rows(img):
        if finished and len(on_disk) < 4:
            time.sleep(0.06)
            on_disk.append((len(finished), len(load_results(tmp_path / "run")) if (tmp_path / "run" / "results").is_dir() else 0))
        return prepare(img)

    ncc.prepare = slow_after_the_first_rows
    evaluate(
        [ds],
        ["ncc"],
        tmp_path / "run",
        built={"ncc": ncc},
        flush_seconds=0.1,
        block_pairs=4,
        lookahead_blocks=1,
        progress=lambda done, total, what: finished.append(done),
    )
    # 0.24 s of preparing images after the first rows came: they are on disk, not still in the buffer
    assert len(on_disk) == 4 and on_disk[-1][0] >= 1 and on_disk[-1][0] == on_disk[-1][1], on_disk


def _evaluate_or_fail(*args, **kwargs):
    """evaluate(), failing the test (not ending pytest's session) when an interrupt escapes it."""
    try:
        return evaluate(*args, **kwargs)
    except KeyboardInterrupt:
        pytest.fail("the interrupt escaped evaluate(): no report, rows not accounted for")


def _physical_rows(run: Path) -> int:
    """Rows in the result parts as written, duplicates included (load_results keeps one per key)."""
    import pandas as pd

    return sum(len(pd.read_parquet(part)) for part in RunStore(run).parts_dir.glob("part-*.parquet"))


@pytest.mark.parametrize("where", ["after the part is written", "after the row is buffered"])
def test_an_interrupt_inside_the_row_writer_is_counted_with_its_row(tmp_path, monkeypatch, where):
    # Ctrl-C landing in writer.add (mid-flush, or between buffering the row and counting it) printed one
    # evaluation fewer than were on disk, and a flush cut short after its part was written wrote the rows again
    from tralign.evaluation.store import RunWriter

    ds = open_dataset(sample_path())
    rows_seen: list[object] = []
    signalled: list[bool] = []
    if where == "after the part is written":
        original = RunStore.append

        def append(self, rows):
            original(self, rows)
            if len(rows_seen) == 3 and not signalled:
                signalled.append(True)
                signal.raise_signal(signal.SIGINT)

        monkeypatch.setattr(RunStore, "append", append)
        flush_seconds = 0.0
    else:
        flush_seconds = 60.0
    original_add = RunWriter.add

    def add(self, row):
        rows_seen.append(row)
        original_add(self, row)
        if where == "after the row is buffered" and len(rows_seen) == 3:
            signal.raise_signal(signal.SIGINT)

    monkeypatch.setattr(RunWriter, "add", add)
    report = _evaluate_or_fail([ds], ["ncc"], tmp_path / "run", flush_seconds=flush_seconds)
    monkeypatch.undo()
    assert report.interrupted and report.attempted == 3
    assert len(load_results(tmp_path / "run")) == 3 and _physical_rows(tmp_path / "run") == 3
    resumed = evaluate([ds], ["ncc"], tmp_path / "run")
    assert resumed.skipped == 3 and resumed.attempted == 7 and not resumed.interrupted
    assert len(load_results(tmp_path / "run")) == 10 and load_results(tmp_path / "run")["pair_id"].is_unique


@pytest.mark.parametrize("jobs", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_a_second_interrupt_while_the_run_stops_loses_no_row(tmp_path, monkeypatch, jobs):
    # the second Ctrl-C landed in the shutdown (here: the last flush, which holds every row): the rows were lost,
    # evaluate ended in a KeyboardInterrupt with no report, and a pool run could hang waiting for its workers
    from tralign.evaluation.store import RunWriter

    ds = open_dataset(sample_path())
    original_flush = RunWriter.flush

    def flush(self):
        if self._buffer:
            signal.raise_signal(signal.SIGINT)
        original_flush(self)

    def stop_after_three(done: int, total: int, what: str) -> None:
        if done == 3:
            monkeypatch.setattr(RunWriter, "flush", flush)
            raise KeyboardInterrupt

    report = _evaluate_or_fail([ds], ["ncc"], tmp_path / "run", progress=stop_after_three, jobs=jobs, flush_seconds=60)
    monkeypatch.undo()
    assert report.interrupted and report.attempted == 3 and report.while_stopping == 1
    assert len(load_results(tmp_path / "run")) == 3
    resumed = evaluate([ds], ["ncc"], tmp_path / "run")
    assert resumed.skipped == 3 and resumed.attempted == 7


def test_a_refused_option_leaves_no_run_folder_behind(tmp_path, monkeypatch):
    # a bad --dask address or start method was refused only after the run folder, its lock, meta.json (with
    # this invocation recorded) and inputs.parquet were written
    from tralign.errors import ConfigError

    ds = open_dataset(sample_path())
    with pytest.raises(ConfigError, match="--dask"):
        evaluate([ds], ["ncc"], tmp_path / "new" / "run", dask="nonsense")
    monkeypatch.setenv("TRALIGN_START_METHOD", "bogus")
    with pytest.raises(ConfigError, match="TRALIGN_START_METHOD"):
        evaluate([ds], ["ncc"], tmp_path / "new" / "run", jobs=2)
    assert not (tmp_path / "new").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    with pytest.raises(ConfigError):
        evaluate([ds], ["ncc"], mine, jobs=2)
    assert mine.is_dir() and list(mine.iterdir()) == []  # the user's folder stays, as it was


@pytest.mark.slow  # two CLI processes with worker processes
@pytest.mark.parametrize("gap", [0.0, 0.3])
def test_ctrl_c_twice_in_a_parallel_cli_run_says_what_was_kept_and_resumes(tmp_path, gap):
    # a second Ctrl-C while a --jobs 2 run shut down printed no message (or hung the driver, which
    # waited for workers that nobody stopped); the count printed is the rows on disk
    import re

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "tralign.cli.main", "evaluate", str(sample_path()), "-m", "orb", "-m", "ncc"]
    cmd += ["--out", str(out), "-q", "--flush-seconds", "0", "-j", "2"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "200"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True)
    try:
        parts_dir = RunStore(out).parts_dir
        deadline = time.time() + 120
        while proc.poll() is None and time.time() < deadline and not list(parts_dir.glob("part-*.parquet")):
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        time.sleep(gap)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # a hang: end it and its workers (its own process group)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    text = " ".join(stderr.decode().split())
    # 130 from the run, or killed by the second SIGINT once the message was out (a shell shows 130 too)
    assert proc.returncode in (130, -signal.SIGINT), text
    kept = re.search(r"interrupted: (\d+) evaluations? of this run saved in", text)
    assert kept, text
    assert int(kept.group(1)) == len(load_results(out)) == _physical_rows(out)
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    frame = load_results(out)
    assert len(frame) == 20 and not frame.duplicated(["method", "pair_id"]).any()


_EVALUATE_WITH_A_STOP_THAT_HANGS = """
import signal, sys, time
from tralign.evaluation import interrupts
from tralign.evaluation.store import RunWriter

added, flush = [], RunWriter.flush

def add(self, row, _add=RunWriter.add):
    _add(self, row)
    added.append(row)
    if len(added) == 3:
        signal.raise_signal(signal.SIGINT)

def hanging_flush(self):
    if interrupts._current is not None and interrupts._current.stopping:
        print("stopping", flush=True)
        time.sleep(120)
    flush(self)

RunWriter.add, RunWriter.flush = add, hanging_flush
from tralign.cli.main import main
sys.argv = ["tralign", *sys.argv[1:]]
main()
"""


@pytest.mark.slow  # two CLI processes
def test_a_third_ctrl_c_ends_a_hanging_stop_and_the_run_resumes(tmp_path):
    # every Ctrl-C while a run stopped was ignored: a stop that hung needed kill -9. The third exits at once
    # (130); the rows already written stay, the lock goes with the process, and the same command resumes
    from tralign.evaluation.interrupts import FORCED_EXIT_MESSAGE

    out = tmp_path / "run"
    args = ["evaluate", str(sample_path()), "-m", "ncc", "--out", str(out), "-q", "--flush-seconds", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", _EVALUATE_WITH_A_STOP_THAT_HANGS, *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        assert proc.stdout.readline() == "stopping\n"  # the first Ctrl-C (the third row) stopped it; now it hangs
        proc.send_signal(signal.SIGINT)
        time.sleep(0.5)
        assert proc.poll() is None  # the second: counted, as before
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 130 and FORCED_EXIT_MESSAGE in " ".join(stderr.split()), stderr
    kept = len(load_results(out))
    assert 1 <= kept <= 3 and kept == _physical_rows(out)
    done = subprocess.run([sys.executable, "-m", "tralign.cli.main", *args], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    frame = load_results(out)
    assert len(frame) == 10 and frame["pair_id"].is_unique
