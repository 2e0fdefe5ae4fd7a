"""Print the foundation result tables of docs/results.md from the run folders of scripts/reproduce.sh.

Usage: python scripts/foundation_tables.py [RUNS_DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import load_results

# Published (RAS 2016, N = 1600, Michigan) and the GRIEF tool ported to OpenCV 4.14, from ANCHORS.md.
GRIEF_ROWS = [
    # (label, preset, paper N=1600, tool N=500 Michigan, tool N=1600 Michigan, tool N=500 Stromovka, tool N=1600 Stromovka)
    ("SIFT/SIFT (oriented)", "grief-sift", 15.8, 23.0, 15.8, 57.4, 49.5),
    ("upright SIFT/SIFT", "grief-usift", 10.6, 25.2, 10.3, 42.6, 25.7),
    ("SURF/SURF", "grief-surf", 8.8, 17.0, 9.1, 42.6, 45.5),
    ("ORB/ORB", "grief-orb", 20.9, 27.6, 19.7, 42.6, 24.8),
    ("BRISK/BRISK", "grief-brisk", 3.0, 25.2, 10.6, 42.6, 32.7),
    ("STAR/BRIEF", "grief-star-brief", 4.5, 6.1, 4.5, 23.8, 16.8),
]


def fail_rates(run: Path) -> dict[str, float]:
    if not run.exists():
        return {}
    table = summarize(load_results(run))
    return {row.method: 100 * row.fail_rate for row in table.itertuples() if row.group == "all" and row.n}


def cell(value: float | None) -> str:
    return "–" if value is None else f"{value:.1f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="?", type=Path, default=Path("runs"), metavar="RUNS_DIR", help="default: runs")
    runs = parser.parse_args(argv).runs
    if not any((runs / name).exists() for name in ("grief-michigan", "grief-stromovka")):
        raise SystemExit(
            f"missing run folders {runs}/grief-michigan and {runs}/grief-stromovka: make them with scripts/reproduce.sh"
        )
    mich, strom = fail_rates(runs / "grief-michigan"), fail_rates(runs / "grief-stromovka")
    print(
        "| detector/descriptor | preset | paper, Michigan N=1600 | GRIEF tool, Michigan N=500 | **tralign, Michigan N=500** "
        "| GRIEF tool, Michigan N=1600 | **tralign, Michigan N=1600** "
        "| GRIEF tool, Stromovka N=500 | **tralign, Stromovka N=500** "
        "| GRIEF tool, Stromovka N=1600 | **tralign, Stromovka N=1600** |"
    )
    print("|---|---|" + "---:|" * 9)
    for label, preset, paper, m500, m1600, s500, s1600 in GRIEF_ROWS:
        ours = [mich.get(f"{preset}:n_features=500"), mich.get(preset), strom.get(f"{preset}:n_features=500"), strom.get(preset)]
        print(
            f"| {label} | `{preset}` | {cell(paper)} | {cell(m500)} | **{cell(ours[0])}** | {cell(m1600)} | **{cell(ours[1])}** "
            f"| {cell(s500)} | **{cell(ours[2])}** | {cell(s1600)} | **{cell(ours[3])}** |"
        )


if __name__ == "__main__":
    main()
