"""Tables of docs/heatmaps.md from run folders: the thesis §5.3.1 layout (N, mean, RMSE,
std, plus failure rate and median) and a paired one-sided Wilcoxon test per comparison.

    python docs/heatmaps_eval.py RUN_DIR [RUN_DIR ...] > tables.md

Statistics come from tralign.evaluation.metrics.summarize and
tralign.evaluation.stats.compare_pair (H1: the map variant has smaller errors, on the
pairs where both have an estimate).
"""

from __future__ import annotations

import sys

import pandas as pd

from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import load_results
from tralign.evaluation.stats import compare_pair

MAPS = ("sky", "selsearch")


def _fmt(value: object, pct: bool = False) -> str:
    if value is None or (isinstance(value, float) and pd.isna(value)):
        return "–"
    return f"{100 * float(value):.1f} %" if pct else f"{float(value):.1f}"


def main(run_dirs: list[str]) -> None:
    results = pd.concat([load_results(d) for d in run_dirs], ignore_index=True)
    results = results.drop_duplicates(["dataset", "method", "pair_id"], keep="last")
    summary = summarize(results).set_index(["dataset", "method"])
    datasets = list(dict.fromkeys(results["dataset"]))
    bases = [m for m in dict.fromkeys(results["method"]) if "+" not in m]
    for base in bases:
        variants = [base] + [f"{base}+{m}" for m in MAPS if f"{base}+{m}" in set(results["method"])]
        header = [f"{ds} {v.replace(base, 'plain') if v == base else '+' + v.split('+', 1)[1]}" for ds in datasets for v in variants]
        print(f"\n**{base}** (N = 500 features; errors in px; failure = no estimate or error > 35 px)\n")
        print("| | " + " | ".join(header) + " |")
        print("|---|" + "---:|" * len(header))
        for label, key, pct in (("pairs", "n", False), ("estimated", "n_estimated", False), ("mean", "mean", False),
                                ("RMSE", "rmse", False), ("std", "std", False), ("median", "median", False),
                                ("failure rate", "fail_rate", True)):
            cells = []
            for ds in datasets:
                for v in variants:
                    value = summary.loc[(ds, v), key] if (ds, v) in summary.index else None
                    cells.append(str(int(value)) if key in ("n", "n_estimated") and value is not None else _fmt(value, pct))
            print(f"| {label} | " + " | ".join(cells) + " |")
    print("\n**Paired one-sided Wilcoxon signed-rank tests** (H1: errors with the map are smaller; pairs where both "
          "have an estimate; zero differences dropped)\n")
    print("| data set | method | map | pairs (both) | equal | only plain | only map | median Δ (px) | W | p |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for base in bases:
        for m in MAPS:
            variant = f"{base}+{m}"
            if variant not in set(results["method"]):
                continue
            for r in compare_pair(results, base, variant, alternative="method-smaller"):
                print(f"| {r.dataset} | {base} | {m} | {r.n} | {r.n_zero} | {r.only_baseline} | {r.only_method} | "
                      f"{_fmt(r.median_diff)} | {_fmt(r.w)} | {'–' if r.p is None else f'{r.p:.3g}'} |")


if __name__ == "__main__":
    main(sys.argv[1:])
