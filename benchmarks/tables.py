"""Markdown tables of docs/results/bench-*.json, for docs/speed.md.

    python benchmarks/tables.py [docs/results]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

COLUMNS = {
    "grief": ["features", "variant", "N", "ms_per_image", "ms_per_pair", "run_s", "tralign_speedup", "same_estimate_as_tralign"],
    "parallel": ["variant", "median_s", "speedup_vs_jobs1", "time_vs_pool", "same_results", "samples_s"],
    "growth": ["pairs", "seconds", "ms_per_pair", "ms_per_pair_vs_smallest", "peak_rss_mb", "rss_vs_smallest", "cache_peak_mb"],
}


def fmt(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.2f}"
    if isinstance(value, list):
        return ", ".join(fmt(v) for v in value)
    return str(value)


def markdown(result: dict) -> str:
    columns = COLUMNS[result["benchmark"]]
    m = result["machine"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(row.get(c, "")) for c in columns) + " |" for row in result["rows"]]
    load = ", ".join(f"{x:.1f}" for x in m.get("load_average") or [])
    after = ", ".join(f"{x:.1f}" for x in m.get("load_average_after") or [])
    lines.append("")
    lines.append(f"Machine: {m['cpu']}, {m['cores']} cores, load average {load} before / {after} after; {m['date']}.")
    return "\n".join(lines)


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/results")
    for path in sorted(folder.glob("bench-*.json")):
        print(f"### {path.name}\n")
        print(markdown(json.loads(path.read_text())))
        print()


if __name__ == "__main__":
    main()
