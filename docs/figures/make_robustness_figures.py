"""Regenerate the figures of docs/robustness.md from the committed robustness summaries
(docs/results/robustness-*.json, written by `tralign robustness summary`), with the same
functions as `tralign report`:

    .venv/bin/python docs/figures/make_robustness_figures.py

writes docs/figures/robustness-curves-<data set>.png and docs/figures/robustness-<method>.png.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd
from PIL import Image

from tralign.reporting.figures import save
from tralign.reporting.robustness_figures import method_summary_figure, robustness_curves_figure

DOCS = Path(__file__).resolve().parents[1]
OUT = DOCS / "figures"


def _small(path: Path) -> None:
    """A 192-colour palette keeps the PNG small enough for the docs."""
    Image.open(path).convert("RGB").quantize(colors=192, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.-]+", "-", text).strip("-")


def main() -> None:
    files = sorted((DOCS / "results").glob("robustness-*.json"))
    loaded = [json.loads(f.read_text()) for f in files]
    summaries = [d for d in loaded if d.get("kind") == "tralign-robustness"]
    cells = pd.concat([pd.DataFrame(d["cells"]) for d in summaries], ignore_index=True)
    ratios = pd.concat([pd.DataFrame(d["ratios"]) for d in summaries], ignore_index=True)
    for dataset in dict.fromkeys(cells["dataset"]):
        path = OUT / f"robustness-curves-{slug(str(dataset))}"
        save(robustness_curves_figure(cells, str(dataset)), path, formats=("png",))
        _small(path.with_suffix(".png"))
        print(path.with_suffix(".png"))
    for method in dict.fromkeys(cells["method"]):
        path = OUT / f"robustness-{slug(str(method))}"
        save(method_summary_figure(cells, ratios, str(method)), path, formats=("png",))
        _small(path.with_suffix(".png"))
        print(path.with_suffix(".png"))


if __name__ == "__main__":
    main()
