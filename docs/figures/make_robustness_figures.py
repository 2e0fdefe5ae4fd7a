"""Regenerate the figures of docs/robustness.md from the committed robustness summaries
(docs/results/robustness-*.json, written by `tralign robustness summary`), with the same
functions as `tralign report`:

    .venv/bin/python docs/figures/make_robustness_figures.py [--out DIR]

writes, for the sets of SETS, robustness-curves-<set>.png (fail % against severity, every
method), robustness-<method>.png (one summary per method) and robustness-ratios.png (every
method's robustness ratio) into DIR (default docs/figures, replacing the committed figures).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pandas as pd
from PIL import Image

from tralign.reporting.figures import save
from tralign.reporting.robustness_figures import method_summary_figure, ratio_figure, robustness_curves_figure

DOCS = Path(__file__).resolve().parents[1]
OUT = DOCS / "figures"
#: (summary file, name in the figures, file stem): the sets every method of the benchmark ran on
SETS = (
    ("robustness-michigan.json", "Michigan", "michigan"),
    ("robustness-stromovka.json", "Stromovka", "stromovka"),
)


def _small(path: Path) -> None:
    """A 192-colour palette keeps the PNG small enough for the docs."""
    Image.open(path).convert("RGB").quantize(colors=192, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9-]+", "-", text).strip("-")  # no ".": save() would take it for a suffix


def _write(fig, stem: str, out: Path = OUT) -> None:
    path = out / stem
    save(fig, path, formats=("png",))
    _small(path.with_suffix(".png"))
    print(path.with_suffix(".png"))


def load(sets=SETS) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The cells and ratios of every set, each set's data set renamed to its name in SETS."""
    cells, ratios = [], []
    for file, name, _ in sets:
        record = json.loads((DOCS / "results" / file).read_text())
        if record.get("kind") != "tralign-robustness":
            raise SystemExit(f"{file}: not a tralign-robustness summary")
        cells.append(pd.DataFrame(record["cells"]).assign(dataset=name))
        ratios.append(pd.DataFrame(record["ratios"]).assign(dataset=name))
    return pd.concat(cells, ignore_index=True), pd.concat(ratios, ignore_index=True)


def main(argv: list[str] | None = None) -> None:
    # Parsed before anything is drawn: --help or a mistyped option must not replace the committed figures.
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUT, help=f"folder for the PNG files (default: {OUT})")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    cells, ratios = load()
    methods = list(dict.fromkeys(cells["method"]))
    for _, name, stem in SETS:
        _write(robustness_curves_figure(cells, name, methods), f"robustness-curves-{stem}", args.out)
    for method in methods:
        _write(method_summary_figure(cells, ratios, str(method)), f"robustness-{slug(str(method))}", args.out)
    _write(ratio_figure(ratios, methods), "robustness-ratios", args.out)


if __name__ == "__main__":
    main()
