"""Options of the command line that are refused where they enter, before any work (no traceback)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from tralign.cli.main import app
from tralign.datasets import sample_path

runner = CliRunner()


@pytest.mark.parametrize("seed", ["-1", str(2**63)])
@pytest.mark.parametrize(
    "command",
    [["simulate", "{data}", "--runs", "1"], ["evolve", "-d", "{data}", "-o", "{out}"], ["train", "-d", "{data}", "-o", "{out}"]],
)
def test_a_seed_numpy_or_int64_cannot_hold_is_a_usage_error(tmp_path, command, seed):
    # -1 was numpy's "expected non-negative integer" traceback (simulate: after every run was driven);
    # 2**63 an OverflowError from torch or from writing the frames table
    args = [a.format(data=sample_path(), out=tmp_path / "out") for a in command]
    result = runner.invoke(app, [*args, "--seed", seed])
    assert result.exit_code == 2, result.output
    assert "--seed" in result.output and not (tmp_path / "out").exists()


def test_validate_max_lines_below_zero_is_a_usage_error(tmp_path):
    # -1 sliced the problem list from the end: one of two errors shown, then "... and 3 more errors"
    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["validate", str(tmp_path / "empty"), "--max-lines", "-1"])
    assert result.exit_code == 2 and "--max-lines" in result.output, result.output


@pytest.mark.parametrize("action", ["info", "clear"])
@pytest.mark.parametrize("kind", ["missing", "file"])
def test_cache_commands_refuse_a_path_that_is_not_a_folder(tmp_path, action, kind):
    # a mistyped folder was "total: 0 entries, 0.0 MB" or "cleared 0.0 MB from ...", exit 0
    path = tmp_path / "cahce"
    if kind == "file":
        path.write_text("mine")
    result = runner.invoke(app, ["cache", action, str(path)])
    assert result.exit_code != 0 and str(path) in str(result.exception)
    assert "cleared" not in result.output and "total" not in result.output
    assert kind == "missing" or path.read_text() == "mine"


def test_output_in_a_legacy_encoding_gets_stand_ins_not_a_traceback(monkeypatch):
    # under an ASCII or Latin-1 locale, printing a table raised UnicodeEncodeError at its first box character
    import io
    import sys

    from tralign.cli.main import tolerant_output

    for errors in ("strict", "surrogateescape"):  # surrogateescape: a C locale's stdout
        raw = io.BytesIO()
        monkeypatch.setattr(sys, "stdout", io.TextIOWrapper(raw, encoding="ascii", errors=errors))
        tolerant_output()
        print("┏━┳━┓ │ 10 pairs × 2 methods… Δ é " + chr(0xDCFF))
        sys.stdout.flush()
        # a file name's undecodable byte (a surrogate escape) is still written as that byte
        assert raw.getvalue() == b"+-+-+ | 10 pairs x 2 methods... ? ? \xff\n"


def test_help_under_an_ascii_locale(tmp_path):
    import os
    import subprocess
    import sys

    env = {**os.environ, "LC_ALL": "C", "PYTHONUTF8": "0"}  # no UTF-8 mode: stdout is ASCII
    done = subprocess.run(
        [sys.executable, "-m", "tralign.cli.main", "evaluate", "--help"], capture_output=True, env=env, timeout=60
    )
    assert done.returncode == 0 and b"Traceback" not in done.stderr, done.stderr.decode(errors="replace")
    assert b"--method" in done.stdout
