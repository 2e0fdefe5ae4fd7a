"""``tralign bench``: the speed benchmarks of ``benchmarks/`` (a source checkout), with tables and JSON."""

from __future__ import annotations

import argparse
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


def route(extra: list[str], parsers: dict[str, argparse.ArgumentParser]) -> dict[str, list[str]]:
    """Each benchmark's share of ``extra``: the options its parser takes (with their values). Under ``all`` the
    scripts take different options (``--sizes`` is growth's, ``--places`` grief's), and every script is handed
    only its own, so one meant for the last does not stop the first, or stop the last after the others ran.
    An option that no benchmark takes is refused here, before any of them starts."""
    routed: dict[str, list[str]] = {name: [] for name in parsers}
    i = 0
    while i < len(extra):
        token = extra[i]
        flag = token.split("=", 1)[0]
        takers = {name: p._option_string_actions[flag] for name, p in parsers.items() if flag in p._option_string_actions}
        if not token.startswith("-") or not takers:
            raise ConfigError(f"no benchmark of {', '.join(parsers)} takes {token!r}")
        takes_value = "=" not in token and next(iter(takers.values())).nargs != 0
        if takes_value and i + 1 == len(extra):
            raise ConfigError(f"{flag} needs a value")
        part = extra[i : i + 2] if takes_value else [token]
        for name in takers:
            routed[name] += part
        i += len(part)
    return routed


def _parser(script: Path) -> argparse.ArgumentParser:
    return runpy.run_path(str(script), run_name=f"tralign_bench_{script.stem}")["make_parser"]()


@app.command("bench", context_settings={"allow_extra_args": True, "ignore_unknown_options": True})
def bench_command(
    ctx: typer.Context,
    name: str = typer.Argument(..., help=f"One of: {', '.join(BENCHMARKS)}, or 'all'."),
    quick: bool = typer.Option(False, "--quick", help="A small version that runs in a few minutes."),
    json_dir: Path = typer.Option(None, "--json-dir", help="Write bench-NAME.json here (e.g. docs/results)."),
) -> None:
    """Run a speed benchmark: one thread per worker, medians, ratios from the same run.

    Extra options go to the benchmark script (e.g. `tralign bench grief --n 500`); with 'all', each
    goes to the scripts that take it, and one that none takes is refused before any runs.
    """
    names = list(BENCHMARKS) if name == "all" else [name]
    for n in names:
        if n not in BENCHMARKS:
            raise ConfigError(f"unknown benchmark {n!r}; known: {', '.join(BENCHMARKS)}, all")
    folder = benchmarks_dir()
    extra = route(ctx.args, {n: _parser(folder / BENCHMARKS[n]) for n in names}) if name == "all" else {name: ctx.args}
    for n in names:
        argv = [*(["--quick"] if quick else []), *(["--json", str(json_dir / f"bench-{n}.json")] if json_dir else []), *extra[n]]
        sys.argv = [str(folder / BENCHMARKS[n]), *argv]
        runpy.run_path(str(folder / BENCHMARKS[n]), run_name="__main__")
