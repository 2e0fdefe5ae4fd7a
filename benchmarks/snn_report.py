"""Numbers and figures for docs/snn.md from `tralign evaluate` run folders.

* summary per method (N, mean, RMSE, std, median, failure rate at 35 px, ms/pair),
* the one-sided Wilcoxon signed-rank test (thesis §5.4) of |error| of a network method
  against a feature aligner on the same pairs (H1: the network's errors are smaller),
* the thesis's Figure 9: similarity curves of a few pairs with the peak transforms.

Usage: python benchmarks/snn_report.py RUN_DIR --network snn --feature star-brief
       [--figure docs/figures/snn-curves.png --dataset /work/shared/data/stromovka]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from tralign.evaluation.runner import load_results
from tralign.evaluation.stats import failures

FAIL_PX = 35.0


def summary(frame: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for method, g in frame.groupby("method", sort=False):
        # a pair without an estimate is a failure; its error enters no mean
        ok = g["abs_error"].dropna().to_numpy()
        signed = (g["estimate"] - g["gt"]).dropna().to_numpy()
        rows.append(
            {
                "method": method,
                "N": len(g),
                "mean": ok.mean(),
                "RMSE": float(np.sqrt(np.mean(signed**2))),
                "std": signed.std(),
                "median": np.median(ok),
                "fail %": 100 * float(np.mean(failures(g, FAIL_PX))),
                "ms/pair": g["runtime_ms"].median(),
            }
        )
    return pd.DataFrame(rows).sort_values("fail %")


def markdown(table: pd.DataFrame) -> str:
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" if c == "method" else "---:" for c in cols) + "|"]
    for _, row in table.iterrows():
        cells = [f"`{row[c]}`" if c == "method" else (f"{row[c]:.0f}" if c == "N" else f"{row[c]:.1f}") for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def wilcoxon(frame: pd.DataFrame, network: str, feature: str) -> str:
    a = frame[frame.method == network].set_index("pair_id")["abs_error"]
    b = frame[frame.method == feature].set_index("pair_id")["abs_error"]
    # no estimate = an unbounded error; use a large finite value so the rank test can use it
    joined = pd.concat([a, b], axis=1, keys=["net", "feat"]).fillna(1e6)
    res = stats.wilcoxon(joined["net"], joined["feat"], alternative="less")
    return (f"Wilcoxon signed-rank, one-sided (H1: |err| of `{network}` < `{feature}`), "
            f"N = {len(joined)} pairs: statistic {res.statistic:.1f}, p = {res.pvalue:.3g}")  # fmt: skip


def figure(dataset: Path, out: Path, methods: list[str], n_pairs: int = 3) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tralign.datasets import open_dataset
    from tralign.methods import make_method
    from tralign.methods.peaks import PEAK_TRANSFORMS, transform_curve

    pairs = list(open_dataset(dataset))
    pick = [pairs[i] for i in np.linspace(0, len(pairs) - 1, n_pairs).astype(int)]
    fig, axes = plt.subplots(len(methods), n_pairs, figsize=(4 * n_pairs, 2.6 * len(methods)), squeeze=False)
    for r, spec in enumerate(methods):
        aligner = make_method(spec)
        for c, pair in enumerate(pick):
            est = aligner.align(*pair.load())
            ax = axes[r][c]
            shifts, sim = est.curve
            for t in PEAK_TRANSFORMS:
                xs, ys = transform_curve(shifts, sim, t)
                ax.plot(xs, ys, lw=1.6 if t == "none" else 0.9, label=t)
            ax.axvline(pair.gt_shift, color="k", ls="--", lw=0.8, label="ground truth")
            ax.set_title(f"{spec} · {pair.id} · gt {pair.gt_shift:+.0f} px", fontsize=8)
            ax.set_xlabel("shift x_live − x_map (px)", fontsize=7)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=70)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--network", action="append", default=[])
    parser.add_argument("--feature", default="star-brief")
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--figure-methods", nargs="*", default=["snn", "snn-slide"])
    args = parser.parse_args()
    frame = pd.concat([load_results(r) for r in args.runs], ignore_index=True)
    for name, g in frame.groupby("dataset"):
        print(f"\n### {name}\n")
        print(markdown(summary(g)))
        for net in args.network:
            if net in set(g.method) and args.feature in set(g.method):
                print("\n" + wilcoxon(g, net, args.feature))
    if args.figure and args.dataset:
        figure(args.dataset, args.figure, args.figure_methods)


if __name__ == "__main__":
    main()
