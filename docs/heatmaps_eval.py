"""Tables of the README (heat-map section) from run folders: the thesis §5.3.1 layout (N, mean, RMSE,
std, plus failure rate and median) and a paired one-sided Wilcoxon test per comparison.

    python docs/heatmaps_eval.py RUN_DIR [RUN_DIR ...] > tables.md
    python docs/heatmaps_eval.py --sky DATA_FOLDER ...   # how often the detector finds sky

Statistics come from tralign.evaluation.metrics.summarize and
tralign.evaluation.stats.compare_pair (H1: the map variant has smaller errors, on the
pairs where both have an estimate).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import load_results
from tralign.evaluation.stats import compare_pair, holm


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
        variants = [base, *sorted(m for m in set(results["method"]) if m.startswith(base + "+"))]
        header = [f"{ds} {'plain' if v == base else '+' + v.split('+', 1)[1]}" for ds in datasets for v in variants]
        print(f"\n**{base}** (N = 500 features; errors in px; failure = no estimate or error > 35 px)\n")
        print("| | " + " | ".join(header) + " |")
        print("|---|" + "---:|" * len(header))
        for label, key, pct in (
            ("pairs", "n", False),
            ("estimated", "n_estimated", False),
            ("mean", "mean", False),
            ("RMSE", "rmse", False),
            ("std", "std", False),
            ("median", "median", False),
            ("failure rate", "fail_rate", True),
        ):
            cells = []
            for ds in datasets:
                for v in variants:
                    value = summary.loc[(ds, v), key] if (ds, v) in summary.index else None
                    cells.append(str(int(value)) if key in ("n", "n_estimated") and value is not None else _fmt(value, pct))
            print(f"| {label} | " + " | ".join(cells) + " |")
    print(
        "\n**Paired one-sided Wilcoxon signed-rank tests** (H1: errors with the map are smaller; pairs where both "
        "have an estimate; zero differences dropped; Holm-adjusted over all rows)\n"
    )
    print("| data set | method | map | pairs (both) | equal | only plain | only map | median Δ (px) | W | p | p (Holm) |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    tests = []
    for base in bases:
        for variant in sorted(m for m in set(results["method"]) if m.startswith(base + "+")):
            tests += [(base, variant, r) for r in compare_pair(results, base, variant, alternative="method-smaller")]
    adjusted = holm([r.p for _, _, r in tests])
    for (base, variant, r), p_holm in zip(tests, adjusted, strict=False):
        print(
            f"| {r.dataset} | {base} | +{variant.split('+', 1)[1]} | {r.n} | {r.n_zero} | {r.only_baseline} | {r.only_method} | "
            f"{_fmt(r.median_diff)} | {_fmt(r.w)} | {'–' if r.p is None else f'{r.p:.3g}'} | "
            f"{'–' if p_holm is None else f'{p_holm:.3g}'} |"
        )


def sky_stats(folders: list[str]) -> None:
    import glob

    import numpy as np

    from tralign.heatmaps.sky import detect_sky
    from tralign.images import load_image

    print("| data set | images | with sky | mean sky share (images with sky) | refined |")
    print("|---|---:|---:|---:|---:|")
    for folder in folders:
        files = sorted(f for f in glob.glob(f"{folder}/**/*.jpg", recursive=True))
        found = [detect_sky(load_image(f)) for f in files]
        with_sky = [r for r in found if r.has_sky]
        share = np.mean([r.sky_fraction for r in with_sky]) if with_sky else float("nan")
        print(
            f"| {folder.rstrip('/').split('/')[-1]} | {len(files)} | {len(with_sky)} | {100 * share:.1f} % | "
            f"{sum(r.refined for r in with_sky)} |"
        )


def cli(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folders", nargs="+", metavar="RUN_DIR", help="run folders (with --sky: data folders)")
    parser.add_argument("--sky", action="store_true", help="how often the sky detector finds sky in the images of data folders")
    args = parser.parse_args(argv)
    for folder in args.folders:
        if not Path(folder).is_dir():
            how = "get the data with `tralign data get`" if args.sky else "make it with the commands in docs/heatmaps.md"
            raise SystemExit(f"missing {'data' if args.sky else 'run'} folder {folder}: {how}")
    (sky_stats if args.sky else main)(args.folders)


if __name__ == "__main__":
    cli()
