"""What a place's neighbours can tell about its shift on Stromovka (issue 22, the ``sequence`` track's ceiling).

The ``sequence`` track gives ``multi`` the map frames within +-1 places, each placed by aligning it against the taught
frame, and on Stromovka it did not gain (docs/results.md). This screen asks why, view by view. For place ``i`` (map
``M_i``, live ``L_i``, shifts ``x_live - x_map`` in pixels) every view below is a chained estimate of
``x_{L_i} - x_{M_i}`` made of tralign's own alignments (``align(a, b) = x_b - x_a``), never of the truth:

* ``direct``: ``align(M_i, L_i)``, the single pair;
* ``map neighbour j`` (the ``sequence`` track's views): ``align(M_j, L_i) + align(M_i, M_j)``;
* ``live chain j`` (the robot's previous / next live frame): ``align(L_j, L_i) + align(M_j, L_j) + align(M_i, M_j)``.
  With ``j = i - 1`` it is causal, what a robot has when it sees ``L_i``.

The truth only counts, with two diagnostics beside: the live chain with the neighbour's *true* shift in place of
``align(M_j, L_j)`` (what is left is the parallax between places, which the chain assumes cancels), and the pairs no
view gets right (the most any choice among these views could do). Two choices without the truth, neither with a
parameter but the failure radius: a live-chain vote (the two live chains replace the direct answer when they agree
within 35 px with each other and both disagree with it by more) and the median of the three. Honesty: a throw-away
pilot of this script had shown each view's failure count before the vote was written down, not the vote's result. Night
renders the live images only, as the grid does.

    python benchmarks/sequence_views.py --json docs/results/sequence-views.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, is_failure, machine, need_data, no_estimate, pin

METHOD = "fuse"
CONDITIONS = ("clean", "night-s0.9")


def alignments(condition: str) -> dict[str, Any]:
    """Every alignment the views need, in pixels, None for no estimate; and each place's ground truth."""
    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.methods import make_method

    dataset = open_dataset(DATA / "stromovka")
    if condition != "clean":
        dataset = with_condition(dataset, "night", severity=0.9)
    aligner = make_method(METHOD)
    pairs = list(dataset.pairs)
    images = [pair.load(color=aligner.color) for pair in pairs]

    def shift(a: Any, b: Any) -> float | None:
        est = aligner.align(a, b)
        return None if est.shift is None or no_estimate(est.shift) else float(est.shift)

    n = len(pairs)
    # step[k] holds the alignments between places k and k + 1, both ways
    step: list[dict[str, float | None]] = []
    for k in range(n - 1):
        (m0, l0), (m1, l1) = images[k], images[k + 1]
        step.append(
            {
                "M_k->M_k+1": shift(m0, m1),
                "M_k+1->M_k": shift(m1, m0),
                "L_k->L_k+1": shift(l0, l1),
                "L_k+1->L_k": shift(l1, l0),
                "M_k->L_k+1": shift(m0, l1),
                "M_k+1->L_k": shift(m1, l0),
            }
        )
    direct = [shift(m, live) for m, live in images]
    gt = [p.gt_shift for p in pairs]
    if any(g is None for g in gt):
        raise SystemExit("every Stromovka place needs its ground truth here")
    return {"gt": [float(g) for g in gt if g is not None], "direct": direct, "step": step}


def add(*terms: float | None) -> float | None:
    return None if any(t is None for t in terms) else float(sum(t for t in terms if t is not None))


def views(a: dict[str, Any], i: int) -> dict[str, float | None]:
    """Place i's chained estimates of x_{L_i} - x_{M_i} (keys: view names)."""
    gt, direct, step = a["gt"], a["direct"], a["step"]
    out: dict[str, float | None] = {"direct": direct[i]}
    if i > 0:  # j = i - 1: step[i - 1] links i - 1 and i
        s = step[i - 1]
        out["map neighbour i-1"] = add(s["M_k->L_k+1"], s["M_k+1->M_k"])
        out["live chain i-1"] = add(s["L_k->L_k+1"], direct[i - 1], s["M_k+1->M_k"])
        out["live chain i-1, true neighbour"] = add(s["L_k->L_k+1"], gt[i - 1], s["M_k+1->M_k"])
    if i + 1 < len(gt):
        s = step[i]
        out["map neighbour i+1"] = add(s["M_k+1->L_k"], s["M_k->M_k+1"])
        out["live chain i+1"] = add(s["L_k+1->L_k"], direct[i + 1], s["M_k->M_k+1"])
        out["live chain i+1, true neighbour"] = add(s["L_k+1->L_k"], gt[i + 1], s["M_k->M_k+1"])
    return out


AGREE_PX = 35.0  # two views agree when within the failure radius of each other


def agree(x: float | None, y: float | None) -> bool:
    return x is not None and y is not None and abs(x - y) <= AGREE_PX


def vote(v: dict[str, float | None]) -> float | None:
    """The two live chains replace the direct answer when they agree with each other within 35 px and both disagree
    with it by more (or it has none)."""
    d, a, b = v["direct"], v.get("live chain i-1"), v.get("live chain i+1")
    if a is None or b is None or not agree(a, b):
        return d
    if not agree(a, d) and not agree(b, d):
        return (a + b) / 2
    return d


def median_of_three(v: dict[str, float | None]) -> float | None:
    import numpy as np

    values = [x for x in (v["direct"], v.get("live chain i-1"), v.get("live chain i+1")) if x is not None]
    return float(np.median(values)) if values else None


def rows_for(condition: str, a: dict[str, Any]) -> list[dict[str, Any]]:
    gt = a["gt"]
    n = len(gt)
    per_place = [views(a, i) for i in range(n)]
    names = [
        "direct",
        "map neighbour i-1",
        "map neighbour i+1",
        "live chain i-1",
        "live chain i+1",
        "live chain i-1, true neighbour",
        "live chain i+1, true neighbour",
    ]
    rows = []
    for name in names:
        places = [i for i in range(n) if name in per_place[i]]
        rows.append(
            {
                "condition": condition,
                "view": name,
                "places": len(places),
                "failures": sum(is_failure(per_place[i][name], gt[i]) for i in places),
            }
        )
    for label, choose in (("live-chain vote", vote), ("median of direct + two live chains", median_of_three)):
        rows.append(
            {
                "condition": condition,
                "view": label,
                "places": n,
                "failures": sum(is_failure(choose(per_place[i]), gt[i]) for i in range(n)),
            }
        )
    groups = {
        "no view right: direct + map neighbours (the sequence track's views)": (
            "direct",
            "map neighbour i-1",
            "map neighbour i+1",
        ),
        "no view right: direct + map neighbours + live chains": (
            "direct",
            "map neighbour i-1",
            "map neighbour i+1",
            "live chain i-1",
            "live chain i+1",
        ),
    }
    for label, group in groups.items():
        beyond = sum(all(is_failure(per_place[i][k], gt[i]) for k in group if k in per_place[i]) for i in range(n))
        rows.append({"condition": condition, "view": label, "places": n, "failures": beyond})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="write the result here")
    args = parser.parse_args()
    need_data("stromovka")
    pin()
    started = machine()
    import numpy as np

    rows: list[dict[str, Any]] = []
    lag1 = None
    for condition in CONDITIONS:
        a = alignments(condition)
        rows += rows_for(condition, a)
        gt = np.asarray(a["gt"])
        lag1 = float(np.corrcoef(gt[:-1], gt[1:])[0, 1])
        print(f"{condition}: done", file=sys.stderr)
    for row in rows:
        row["fail %"] = round(100 * row["failures"] / row["places"], 1)
    result = {"method": METHOD, "dataset": "stromovka", "ground_truth_lag1_correlation": lag1, "rows": rows}
    finish("sequence_views", result, args.json, started)
    from common import table

    print(table(rows, ["condition", "view", "places", "failures", "fail %"]))


if __name__ == "__main__":
    main()
