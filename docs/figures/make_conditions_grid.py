"""Regenerate docs/figures/conditions-grid.png: one bundled sample image under every
synthetic condition at the default severity (0.6) and at 0.9, seed 0.

    .venv/bin/python docs/figures/make_conditions_grid.py [--out FILE]

FILE defaults to docs/figures/conditions-grid.png (the committed figure, replaced).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image

from tralign.datasets import sample_path
from tralign.images.conditions import CONDITIONS

OUT = Path(__file__).with_name("conditions-grid.png")


def main(argv: list[str] | None = None) -> None:
    # Parsed before anything is drawn: --help or a mistyped option must not replace the committed figure.
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUT, help=f"the PNG file to write (default: {OUT})")
    path = parser.parse_args(argv).out
    img = cv2.imread(str(sample_path() / "season_00" / "000000070.jpg"))
    names = list(CONDITIONS)
    fig, axes = plt.subplots(len(names) + 1, 2, figsize=(8.0, 1.6 * (len(names) + 1)), dpi=95)
    axes[0, 0].imshow(img[:, :, ::-1])
    axes[0, 0].set_title("clean (real image, Stromovka sample)", fontsize=8)
    axes[0, 1].axis("off")
    for row, name in enumerate(names, start=1):
        for col, severity in enumerate((0.6, 0.9)):
            out = CONDITIONS[name](img, rng=np.random.default_rng(0), severity=severity)
            axes[row, col].imshow(out[:, :, ::-1])
            axes[row, col].set_title(f"{name}(synthetic), severity {severity}", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout(pad=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    plt.close(fig)
    # A 192-colour palette keeps the file small enough for the docs.
    Image.open(path).convert("RGB").quantize(colors=192, method=Image.Quantize.MEDIANCUT).save(path, format="png", optimize=True)
    print(f"{path}: {path.stat().st_size / 1024:.0f} KB")


if __name__ == "__main__":
    main()
