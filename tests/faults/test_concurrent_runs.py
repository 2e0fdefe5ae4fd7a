"""Two writers on one run folder: the second stops at once naming the first, and nothing is lost."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tralign.datasets import open_dataset, sample_path
from tralign.evaluation.runner import evaluate, load_results
from tralign.evaluation.store import RunFolderBusy, RunStore

HOLD_LOCK = (
    "import sys; from tralign.evaluation.store import RunStore\n"
    "with RunStore(sys.argv[1]).locked():\n"
    "    print('locked', flush=True); sys.stdin.read()\n"
)


def _env() -> dict[str, str]:
    src = str(Path(__file__).resolve().parents[2] / "src")
    return {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", ""), "OMP_NUM_THREADS": "1"}


@pytest.fixture
def holder(tmp_path):
    """Another process holding the run folder until the test ends."""
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(run)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_env()
    )
    assert proc.stdout.readline().strip() == "locked"
    yield run, proc
    proc.stdin.close()
    proc.wait(timeout=30)


def test_second_writer_is_refused_with_the_pid_of_the_first(holder):
    run, proc = holder
    with pytest.raises(RunFolderBusy, match=rf"run folder .*run is in use by process {proc.pid}"):
        evaluate([open_dataset(sample_path())], ["phase-correlation"], run)
    assert not (run / "meta.json").exists() and not (run / "results").exists()


def test_the_folder_is_free_again_when_the_holder_dies(holder, tmp_path):
    run, proc = holder
    proc.kill()  # no clean-up in the holder: the kernel drops its lock
    proc.wait(timeout=30)
    report = evaluate([open_dataset(sample_path())], ["phase-correlation"], run)
    assert report.attempted == 10 and len(load_results(run)) == 10


@pytest.mark.slow  # starts the whole CLI in a second process
def test_cli_names_the_busy_folder_instead_of_an_unreadable_part(holder):
    run, proc = holder
    done = subprocess.run(
        [sys.executable, "-m", "tralign.cli.main", "evaluate", str(sample_path()), "-m", "ncc", "-o", str(run), "-q"],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=120,
    )
    assert done.returncode == 2
    assert f"is in use by process {proc.pid}" in done.stderr and "unreadable" not in done.stderr


@pytest.mark.slow
def test_two_racing_evaluations_keep_every_row_and_every_invocation(tmp_path):
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "tralign.cli.main", "evaluate", str(sample_path()), "-o", str(run), "-q", "--flush-seconds", "0"]
    procs = [
        subprocess.Popen([*cmd, "-m", method], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
        for method in ("ncc", "phase-correlation")
    ]
    outcomes = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    finished = [m for m, (rc, _) in zip(("ncc", "phase-correlation"), outcomes, strict=False) if rc == 0]
    for rc, err in outcomes:
        assert rc == 0 or (rc == 2 and "is in use by process" in err), err
    assert finished, outcomes
    meta = RunStore(run).read_meta()
    assert sorted(m for inv in meta["invocations"] for m in inv["methods"]) == sorted(finished)
    frame = load_results(run)
    assert sorted(frame["method"].unique()) == sorted(finished) and len(frame) == 10 * len(finished)


def test_the_busy_message_names_the_holders_host(holder):
    import socket

    run, proc = holder
    host = "".join(c for c in socket.gethostname() if c.isascii() and (c.isalnum() or c in "-._"))[:40]
    with pytest.raises(RunFolderBusy, match=rf"in use by process {proc.pid} on {re.escape(host)};"):
        with RunStore(run).locked():
            pass
