"""Small builders shared by the fault-injection tests (real sample images, tiny manifests)."""

from __future__ import annotations

import csv
import os
import resource
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from tralign.cli.main import main
from tralign.datasets import sample_path


def sample_images(dest: Path, n: int = 2, scale: float = 1.0) -> list[tuple[str, str]]:
    """Copy ``n`` summer/winter pairs of the bundled sample to ``dest`` as places 0..n-1 of
    a season-folder layout (resized by ``scale`` to keep slow methods quick); returns their
    relative paths."""
    pairs = []
    for i in range(n):
        for season in ("season_00", "season_01"):
            (dest / season).mkdir(parents=True, exist_ok=True)
            source, target = sample_path() / season / f"{i * 10:09d}.jpg", dest / season / f"{i:09d}.png"
            img = cv2.imread(str(source))
            cv2.imwrite(
                str(target), cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) if scale != 1 else img
            )
        pairs.append((f"season_00/{i:09d}.png", f"season_01/{i:09d}.png"))
    return pairs


def write_csv(path: Path, rows: list[dict[str, object]], header: list[str] | None = None) -> Path:
    header = header or list(rows[0])
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)
    return path


def run_bounded(
    args: list[str], memory_bytes: int = 3 << 30, timeout: float = 120, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """``python ARGS`` in a child process that can neither hang the test run (``timeout``) nor
    take the machine down (its address space capped at ``memory_bytes`` with RLIMIT_AS): a
    regression fails the test, it never reaches the OOM killer. A timeout is a failed test too."""

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))

    # a wide console: rich would wrap a long path in the middle of a file name
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "COLUMNS": "1000", **(env or {})}
    try:
        return subprocess.run(
            [sys.executable, *args], capture_output=True, text=True, timeout=timeout, preexec_fn=limit, env=environment
        )
    except subprocess.TimeoutExpired:
        raise AssertionError(f"still running after {timeout} s (a hang): {' '.join(args)[:200]}") from None


def tralign_bounded(*args: object, memory_bytes: int = 3 << 30, timeout: float = 120) -> subprocess.CompletedProcess:
    """The ``tralign`` command line, as :func:`run_bounded` runs it."""
    return run_bounded(["-m", "tralign.cli.main", *map(str, args)], memory_bytes=memory_bytes, timeout=timeout)


def tralign(monkeypatch, capsys, *args: object) -> tuple[int, str, str]:
    """Run the command line in this process: its exit status, stdout and stderr (never a traceback)."""
    monkeypatch.setattr(sys, "argv", ["tralign", *map(str, args)])
    # as run_bounded: messages are not wrapped at 80 columns, which would split a long temporary path
    # (pytest-xdist's are longer) and the file name the test looks for
    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit) as exit_info:
        main()
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return exit_info.value.code or 0, out, err


def alias_bomb(tail: str) -> str:
    """A YAML "billion laughs" document: nine levels of aliases, each repeating the one before nine
    times (9**9 items once expanded), then ``tail`` pointing at the last level (``*i``)."""
    return (
        "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n"
        + "".join(f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join(['*' + chr(97 + i)] * 9)}]\n" for i in range(8))
        + tail
    )
