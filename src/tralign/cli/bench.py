"""``tralign bench``: the speed benchmarks of ``benchmarks/`` (a source checkout), with tables and JSON."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.errors import ConfigError

BENCHMARKS = {
    "grief": "bench_grief.py",  # tralign vs GRIEF's match_all work and vs a bare OpenCV loop
    "parallel": "bench_parallel.py",  # --jobs 2 vs --jobs 1, --dask local vs as many workers without Dask
    "growth": "bench_growth.py",  # 1,000 to 100,000 pairs: time and peak RSS
}


def benchmarks_dir() -> Path:
    folder = Path(__file__).resolve().parents[3] / "benchmarks"
    if not (folder / "common.py").is_file():
        raise ConfigError(
            "tralign bench needs a source checkout (the benchmarks/ folder next to src/); it is not installed with the package"
        )
    return folder


@app.command("bench", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def bench_command(
    ctx: typer.Context,
    name: str = typer.Argument(..., help=f"One of: {', '.join(BENCHMARKS)}, or 'all'."),
    quick: bool = typer.Option(False, "--quick", help="A small version that runs in a few minutes."),
    json_dir: Path = typer.Option(None, "--json-dir", help="Write bench-NAME.json here (e.g. docs/results)."),
) -> None:
    """Run a speed benchmark: one thread per worker, medians, ratios from the same run.

    Extra options go to the benchmark script (e.g. `tralign bench grief --n 500`).
    """
    names = list(BENCHMARKS) if name == "all" else [name]
    for n in names:
        if n not in BENCHMARKS:
            raise ConfigError(f"unknown benchmark {n!r}; known: {', '.join(BENCHMARKS)}, all")
    folder = benchmarks_dir()
    for n in names:
        argv = [*(["--quick"] if quick else []), *(["--json", str(json_dir / f"bench-{n}.json")] if json_dir else []), *ctx.args]
        sys.argv = [str(folder / BENCHMARKS[n]), *argv]
        runpy.run_path(str(folder / BENCHMARKS[n]), run_name="__main__")
