"""How often the grid screens' per-cell clause passes a candidate that is truly better (issue 21).

``mimic_lodo.no_loss`` lets no cell of the robustness grid fail on more than one rendition more than
``fuse``. Three screens (STAR/GRIEF, STAR/GRIEF evolved under synthetic conditions, the Siamese
member's ``template=both``) gained over the grid and failed that clause by one cell. This asks what
the clause can do: keep each screen's number of discordant renditions per cell (fixed + broken, the
19 cells but the grid) as measured, let each discordant rendition be a fix with probability ``q``
independently (``q = 0.5``: no better than ``fuse``; the grid's observed share of fixes is the
screen's own ``q``), and count, over 20,000 draws, how often

* ``count``: no cell has broken - fixed >= 2 (the clause as the screens applied it), and
* ``mcnemar``: no cell's one-sided exact McNemar test of a *loss* (H1: more broken than fixed) has
  p < 0.05 (a clause whose false alarms are bounded per cell instead).

Nothing here chooses a parameter of a method; it describes the decision rule. The clause of every
screen stays the one committed with it.

    python benchmarks/rule_power.py --json docs/results/rule-power.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
SCREENS = {
    "grief-member-lodo.json": "STAR/GRIEF for STAR/BRIEF",
    "grief-aug-lodo.json": "STAR/GRIEF (augmented evolution) for STAR/BRIEF",
    "template-lodo.json": "Siamese member template=both",
}
FIX_SHARES = (0.5, 0.6, 0.7, 0.8)
DRAWS = 20_000


def loss_limits(discordant: list[int], alpha: float = 0.05) -> list[int]:
    """Per cell, the fewest broken renditions (of its discordant ones) that the one-sided exact McNemar test calls a
    loss at ``alpha`` (one more than the cell's discordant count when none can)."""
    from scipy.stats import binom

    return [next((k for k in range(d + 1) if binom.sf(k - 1, d, 0.5) < alpha), d + 1) for d in discordant]


def pass_rates(discordant: list[int], share: float, seed: int = 0) -> dict[str, float]:
    import numpy as np

    d = np.asarray(discordant)
    fixed = np.random.default_rng(seed).binomial(np.broadcast_to(d, (DRAWS, len(d))), share)
    broken = d - fixed
    limits = np.asarray(loss_limits(discordant))
    return {"count": float(np.mean((broken - fixed <= 1).all(axis=1))), "mcnemar": float(np.mean((broken < limits).all(axis=1)))}


def rows() -> list[dict[str, Any]]:
    out = []
    for name, label in SCREENS.items():
        cells = json.loads((RESULTS / name).read_text())["cells"]
        for dataset in ("michigan", "stromovka"):
            fused = [c for c in cells if c["dataset"] == dataset and c.get("role", "fused").startswith("fused")]
            per_cell = [c["fixed"] + c["broken"] for c in fused if c["cell"] != "grid"]
            grid = next(c for c in fused if c["cell"] == "grid")
            observed = grid["fixed"] / max(grid["fixed"] + grid["broken"], 1)
            row: dict[str, Any] = {
                "screen": label,
                "dataset": dataset,
                "discordant renditions (grid)": grid["fixed"] + grid["broken"],
                "observed share of fixes": round(observed, 2),
            }
            for share in (*FIX_SHARES, observed):
                rates = pass_rates(per_cell, share)
                tag = "observed q" if share == observed else f"q {share:g}"
                row[f"count clause passes ({tag})"] = round(rates["count"], 2)
                row[f"McNemar clause passes ({tag})"] = round(rates["mcnemar"], 2)
            out.append(row)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    table = rows()
    for row in table:
        print(row)
    finish("rule_power", {"draws": DRAWS, "rows": table}, args.json, started)


if __name__ == "__main__":
    main()
