"""A toy robustness run with known results, shared by the robustness tests.

Two methods on 10 pairs at 5 places, clean plus night and fog at severities 0.3 and 0.9. In a
cell with ``f`` failures the first ``f`` pairs have no estimate and pair ``i >= f`` has
``|error| = i`` px with confidence 1, so: fail rate ``f / 10``, median ``median(f..9)``, AURC
``f^2 / 100`` (every failure is one block of least confident pairs at the end).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from test_stats import results_frame

N_PAIRS = 10
#: failures per cell and method; the robustness ratios are A 2.75 (plain), B 1.75 (smoothed)
FAILURES = {
    "A": {("clean", 0.0): 1, ("night", 0.3): 2, ("night", 0.9): 5, ("fog", 0.3): 1, ("fog", 0.9): 3},
    "B": {("clean", 0.0): 0, ("night", 0.3): 0, ("night", 0.9): 1, ("fog", 0.3): 0, ("fog", 0.9): 2},
}
RATIOS = {"A": ((2 + 5 + 1 + 3) / 40) / 0.1, "B": np.mean([1, 2, 1, 3]) / 10 / 0.1}


def toy_results(dataset: str = "toy") -> pd.DataFrame:
    rows = []
    for method, cells in FAILURES.items():
        for (condition, severity), f in cells.items():
            for i in range(N_PAIRS):
                synthetic = condition != "clean"
                suffix = "" if not synthetic else f"@{condition}" + ("" if severity == 0.6 else f"-s{severity:g}")
                rows.append(
                    {
                        "dataset": dataset,
                        "method": method,
                        "pair_id": f"p{i}{suffix}",
                        "position": i % 5,
                        "sequence": "s",
                        "condition": f"{condition}(synthetic, s={severity:g})" if synthetic else "day",
                        "tags": f"synthetic;from:day;severity:{severity:g}" if synthetic else "",
                        "abs_error": None if i < f else float(i),
                        "estimate": None if i < f else float(i),
                        "confidence": None if i < f else 1.0,
                        "status": "no-estimate" if i < f else "ok",
                    }
                )
    return results_frame(rows)


def expected_median(f: int) -> float:
    return float(np.median(np.arange(f, N_PAIRS)))
