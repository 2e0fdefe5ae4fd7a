"""tralign.cli.lifecycle: a command's own process may skip the teardown; any other process is left alone."""

from __future__ import annotations

import gc
import subprocess
import sys

from tralign.cli import lifecycle


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False)


def test_nothing_changes_in_a_process_that_is_not_the_command_s():
    # pytest's process never calls own_process (CliRunner does not go through main)
    threshold, frozen = gc.get_threshold(), gc.get_freeze_count()
    lifecycle.settle_imports()
    lifecycle.end_now(3)  # would end pytest here if it did anything
    assert gc.get_threshold() == threshold
    assert gc.get_freeze_count() == frozen


def test_end_now_runs_the_exit_handlers_flushes_and_exits_with_the_code():
    done = _run(
        "import atexit, sys\n"
        "from tralign.cli import lifecycle\n"
        "lifecycle.own_process()\n"
        "atexit.register(lambda: print('handler ran'))\n"
        "print('written before', end=' ')\n"
        "sys.stderr.write('to stderr')\n"
        "lifecycle.end_now(3)\n"
        "print('never')\n"
    )
    assert done.returncode == 3
    assert done.stdout == "written before handler ran\n"
    assert done.stderr == "to stderr"


def test_settle_imports_freezes_and_collects_less_often_in_the_command_s_process():
    done = _run(
        "import gc\n"
        "from tralign.cli import lifecycle\n"
        "lifecycle.own_process()\n"
        "lifecycle.settle_imports()\n"
        "print(gc.get_threshold()[0], gc.get_freeze_count() > 0, gc.isenabled())\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["20000", "True", "True"]


def _small_run(run):
    from tralign.evaluation.store import COLUMNS, RunStore

    rows = [
        {c: None for c in COLUMNS}
        | {
            "dataset": "d",
            "method": m,
            "pair_id": f"p{i}",
            "condition": "c",
            "sequence": "s",
            "position": i,
            "tags": "",
            "gt": 0.0,
            "estimate": float(i % 5),
            "abs_error": float(i % 5),
            "status": "ok",
            "runtime_ms": 1.0,
            "finished_at": float(i),
        }
        for m in ("a", "b")
        for i in range(12)
    ]
    store = RunStore(run)
    store.append(rows)
    store.write_meta({"created": "test", "datasets": {}, "invocations": [], "methods": {}})


def test_the_report_command_ends_through_the_program_with_its_files_written(tmp_path):
    run = tmp_path / "run"
    _small_run(run)
    out = tmp_path / "report"
    done = subprocess.run(
        [sys.executable, "-m", "tralign.cli.main", "report", str(run), "-o", str(out), "--no-figures", "--resamples", "20"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(out / "index.html")  # flushed before the process ended
    assert "</html>" in (out / "index.html").read_text(encoding="utf-8")
    assert (out / "tables.md").read_text(encoding="utf-8").startswith("# tralign report")


def test_main_called_inside_another_program_leaves_its_process_running(tmp_path):
    # as the fault tests call it: main() in the caller's process must return (SystemExit), never end it
    run = tmp_path / "run"
    _small_run(run)
    done = _run(
        "import sys\n"
        "from tralign.cli.main import main\n"
        f"sys.argv = ['tralign', 'report', {str(run)!r}, '-o', {str(tmp_path / 'r')!r}, '--no-figures', '--resamples', '20']\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as done:\n"
        "    print('returned', done.code)\n"
        "print('still running')\n"
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-2:] == ["returned 0", "still running"]
