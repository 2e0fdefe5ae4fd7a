"""Markdown tables of docs/fusion-confidence.md from the saved summaries (docs/results/fusion-*.json).

python benchmarks/fusion_tables.py docs/results/fusion-michigan.json [more.json ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f}"


def px(v: float | None) -> str:
    return "–" if v is None else f"{v:.1f}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", type=Path, help="fusion summaries (tralign summary --format json)")
    for path in parser.parse_args(argv).files:
        if not path.is_file():
            parser.error(f"{path}: no such file (docs/fusion-confidence.md lists the commands that write it)")
        rows = [r for r in json.loads(path.read_text()) if r["group"] == "all"]
        print(f"\n`{path}`\n")
        print("| method | N | fail % | median px | AURC % | fail % at 90 % coverage | ECE | ms/pair |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        for r in rows:
            ece = "–" if r.get("ece") is None else f"{r['ece']:.3f}"
            ms = "–" if r.get("ms_per_pair") is None else f"{r['ms_per_pair']:.0f}"
            name = r["method"].replace("|", "\\|")  # a literal | would split the Markdown cell
            aurc = "–" if r.get("aurc") is None else f"{100 * r['aurc']:.2f}"
            print(
                f"| `{name}` | {r['n']} | {pct(r['fail_rate'])} | {px(r['median'])} | {aurc} | "
                f"{pct(r.get('fail_at_90'))} | {ece} | {ms} |"
            )


if __name__ == "__main__":
    main()
