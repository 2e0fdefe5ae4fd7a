"""One table of what every technique tried for issue 21 did inside ``fuse``, leave-one-data-set-out.

Each screen wrote its own JSON (docs/results/) with its own columns; this reads those measured inside
``fuse`` (the fusion rule, an augmented Siamese head, ``+deglare``, ``+reblur``, a fourth member,
LighterGlue in place of or beside the XFeat votes, a fourth member from another keypoint family,
night-only weights, calibrated selection, the restoring network, glare-only weights, the augmented head where
the live image is veiled, ``+mimic``, ``ncc`` where ``fuse`` is unsure, STAR/GRIEF for STAR/BRIEF,
the Siamese curve from both windows, two witnesses agreeing against ``fuse``, the Siamese member at 96 px where
the live image is dark, a learned arbiter among six answers, map-guided dense XFeat matching) and writes
their rows in one shape:
the technique, the set it was chosen (or trained) on, the set it is reported on, the condition, the
pairs, ``fuse``'s failures and the technique's, pairs fixed / broken, and the one-sided exact McNemar
p of "fails less often" as each screen computed it. Nothing is recomputed. Techniques screened on
the members only (``+lit`` alone, the coarser XFeat scale, the descriptor adapter) are in the pages
that report them.

    python benchmarks/technique_summary.py --json docs/results/night-techniques.json
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
OTHER = {"michigan": "stromovka", "stromovka": "michigan"}


def _load(name: str) -> dict[str, Any]:
    return json.loads((RESULTS / name).read_text())


def _row(
    technique: str, tuned: str, condition: str, n: int, base_pct: float, new_pct: float, fixed_broken: Any, p: float
) -> dict:
    if isinstance(fixed_broken, str):
        fixed, broken = (int(v) for v in fixed_broken.split("/"))
    else:
        fixed, broken = fixed_broken
    return {
        "technique": technique,
        "chosen on": tuned,
        "reported on": OTHER[tuned],
        "condition": condition,
        "n": n,
        "fuse failures": round(base_pct * n / 100),
        "with it": round(new_pct * n / 100),
        "fixed / broken": f"{fixed} / {broken}",
        "p": round(float(p), 3),
    }


def _count_row(
    technique: str, tuned: str, condition: str, n: int, base_failures: int, new_failures: int, fixed_broken: Any, p: float
) -> dict:
    """:func:`_row` from failure counts instead of percentages."""
    return _row(technique, tuned, condition, n, 100 * base_failures / n, 100 * new_failures / n, fixed_broken, p)


def _table_rows(technique: str, name: str, new_column: str, tuned_key: str = "tuned_on") -> list[dict]:
    d = _load(name)
    return [
        _row(
            technique,
            d[tuned_key],
            r["condition"],
            r["n"],
            r["fuse fail %"],
            r[new_column],
            r["fixed / broken"],
            r["p (one-sided)"],
        )
        for r in d["rows"]
    ]


def _cell_label(cell: str) -> str:
    """A robustness run's cell name in this table's form: ``glare-s0.3`` -> ``glare-0.3``, ``glare`` -> ``glare-0.6``."""
    cell = cell.replace("-s", "-") if "-s" in cell else cell
    return cell if cell == "clean" or cell[-1].isdigit() else f"{cell}-0.6"


def _glare_weight_rows(name: str, label: str) -> list[dict]:
    """A glare-weights screen's glare cells (its other gated cells moved by at most a pair: docs/night.md's table)."""
    out = []
    for r in _load(name)["rows"]:
        if r["cell"].startswith("glare-"):
            n = r["n"]
            out.append(
                _count_row(
                    f"glare-only member weights{label} (pick: {r['pick star/xfeat/snn']})",
                    r["tuned_on"],
                    r["cell"],
                    n,
                    r["fuse_failures"],
                    r["pick_failures"],
                    (r["fixed"], r["broken"]),
                    r["p_better"],
                )
            )
    return out


def _cell_rows(name: str, key: str, technique: str, keep: Callable[[dict], bool]) -> list[dict]:
    """A grid screen's per-cell rows (``mimic_lodo.compare``'s shape, under ``key``, fused candidate against ``fuse``,
    labelled by the set reported on) that ``keep`` selects; the whole grid as ``grid (19 cells)``."""
    out = []
    for r in _load(name).get(key, []):
        if r.get("role", "fused").startswith("fused") and keep(r):
            n = r["renditions"]
            cell = "grid (19 cells)" if r["cell"] == "grid" else _cell_label(r["cell"])
            counts = (r["plain"], r["mimic"], (r["fixed"], r["broken"]), r["p"])
            out.append(_count_row(technique, OTHER[r["dataset"]], cell, n, *counts))
    return out


def _mimic_moved(r: dict) -> bool:
    """``+mimic``'s cells: clean, glare and every cell it moved (elsewhere the gate stays shut)."""
    return r["cell"] != "grid" and (r["cell"] == "clean" or r["cell"].startswith("glare") or bool(r["fixed"] or r["broken"]))


def _headline(r: dict) -> bool:
    """A screen that moves every cell: clean, night and glare at 0.9, and the grid."""
    return r["cell"] in ("clean", "night-s0.9", "glare-s0.9", "grid")


def _pick_rows(name: str, technique: str) -> list[dict]:
    """The rows of a screen whose JSON counts failures of ``fuse`` and of the pick (``failures_fuse``/``_pick``)."""
    return [
        _count_row(
            f"{technique} (pick: {r['pick']})",
            r["tuned_on"],
            r["condition"],
            r["n"],
            r["failures_fuse"],
            r["failures_pick"],
            (r["fixed"], r["broken"]),
            r["p_better"],
        )
        for r in _load(name)["rows"]
    ]


def rows() -> list[dict]:
    out: list[dict] = []
    for tuned in ("michigan", "stromovka"):
        out += _table_rows(
            "fusion rule (members with/without +lit, weighting, normalisation)",
            f"night-lodo-{tuned}-to-{OTHER[tuned]}.json",
            "pick fail %",
        )
    for tuned in ("michigan", "stromovka"):
        out += _table_rows(
            "Siamese head trained with condition augmentation",
            f"night-heads-fuse-{tuned}-to-{OTHER[tuned]}.json",
            "with the augmented head fail %",
            "trained_on",
        )
    for tuned in ("michigan", "stromovka"):
        out += _table_rows("+deglare on every member", f"glare-fuse-{tuned}-to-{OTHER[tuned]}.json", "pick fail %")
    for tuned in ("michigan", "stromovka"):
        out += _table_rows("+reblur on the gaining members", f"reblur-fuse-{tuned}-to-{OTHER[tuned]}.json", "variant fail %")
    for r in _load("multiscale-fuse.json")["rows"]:
        tech = f"fourth member, coarser XFeat scale (pick: {r['pick']})"
        out.append(
            _row(
                tech,
                r["tuned_on"],
                r["condition"],
                r["n"],
                r["fail_pct_fuse"],
                r["fail_pct_pick"],
                (r["fixed"], r["broken"]),
                r["p_better"],
            )
        )
    out += _pick_rows("lighterglue-fuse.json", "LighterGlue in place of (R) or beside (A) the XFeat votes")
    out += _pick_rows("fourth-member.json", "fourth member from another keypoint family: SIFT, SURF, BRISK or ORB")
    for r in _load("arbiter-lodo.json")["rows"]:
        out.append(
            _count_row(
                "learned arbiter: one of six answers per pair (logistic regression)",
                r["tuned_on"],
                r["condition"],
                r["n"],
                r["failures_fuse"],
                r["failures_arbiter"],
                (r["fixed"], r["broken"]),
                r["p_better"],
            )
        )
    for r in _load("night-weights.json")["rows"]:
        tech = f"night-only member weights (pick: {r['pick star/xfeat/snn']})"
        out.append(
            _row(
                tech,
                r["tuned_on"],
                "night-0.9",
                r["n"],
                r["fail_pct_fuse"],
                r["fail_pct_pick"],
                (r["fixed"], r["broken"]),
                r["p_better"],
            )
        )
    for r in _load("calibrated-select.json")["rows"]:
        n = r["n"]
        out.append(
            _count_row(
                "one member per pair by calibrated confidence",
                r["calibrated_on"],
                r["condition"],
                n,
                r["fuse_failures"],
                r["selection_failures"],
                (r["fixed"], r["broken"]),
                r["p_better"],
            )
        )
    for r in _load("night-denoise.json")["rows"]:
        if r["method"] == "fuse":
            n = r["n"]
            tech = "restoring network before every member"
            out.append(
                _count_row(
                    tech,
                    r["trained_on"],
                    "night-0.9",
                    n,
                    r["failures_plain"],
                    r["failures_restored"],
                    (r["fixed"], r["broken"]),
                    r["p_better"],
                )
            )
    for name, label in (("glare-weights.json", ""), ("glare-weights-mimic.json", ", re-toned members")):
        out += _glare_weight_rows(name, label)
    for r in _load("veiled-head.json")["rows"]:
        # Cells where the gate opened on a few pairs and changed none are in docs/night.md's own table.
        if not (r["cell"].startswith(("glare", "fog")) or r["fixed"] or r["broken"]):
            continue
        n = r["n"]
        out.append(
            _count_row(
                "augmented Siamese head where the live image is veiled (+deglare's gate)",
                OTHER[r["reported_on"]],
                _cell_label(r["cell"]),
                n,
                r["fuse_failures"],
                r["candidate_failures"],
                (r["fixed"], r["broken"]),
                r["p_better"],
            )
        )
    out += _cell_rows(
        "mimic-lodo.json", "fused_rows", "+mimic on the members both sets picked (the map given the glared live image's tones)",
        _mimic_moved,
    )  # fmt: skip
    out += _cell_rows("fallback-lodo.json", "cells", "ncc where fuse's confidence is below the pick", _headline)
    out += _cell_rows("grief-member-lodo.json", "cells", "STAR/GRIEF (evolved on the other set) for STAR/BRIEF", _headline)
    out += _cell_rows(
        "grief-aug-lodo.json", "cells", "STAR/GRIEF evolved under synthetic conditions for STAR/BRIEF", _headline
    )  # fmt: skip
    out += _cell_rows(
        "template-lodo.json", "cells", "Siamese member's curve from both images' windows (template=both)", _headline
    )  # fmt: skip
    out += _unfitted_rows("witness-lodo.json", "template=both and ncc agreeing against fuse take over")
    out += _unfitted_rows("range-end.json", "Siamese curve left out where its maximum is at an end of its range")
    out += _cell_rows(
        "dark-height.json", "cells", "Siamese member at 96 px where the live image's mean grey is below a threshold", _headline
    )  # fmt: skip
    out += _guided_rows("guided.json")
    out += _guided_rows("guided-mutual.json")  # the second variant (mutual=true), under the first's rule
    return out


def _guided_rows(name: str) -> list[dict]:
    """Map-guided dense matching in place of (R, R') or beside (A, A') the XFeat votes: no parameter, each set reports
    itself."""
    out = []
    for r in _load(name)["rows"]:
        if r["candidate"].startswith(("R:", "A:", "R':", "A':")):
            technique = f"map-guided dense XFeat matching, {r['candidate']}"
            counts = (r["n"], r["failures_fuse"], r["failures"], (r["fixed"], r["broken"]), r["p_better"])
            row = _count_row(technique, OTHER[r["dataset"]], r["condition"], *counts)
            out.append({**row, "chosen on": "none (no parameter)", "reported on": r["dataset"]})
    return out


def _unfitted_rows(name: str, technique: str) -> list[dict]:
    """The headline cells of a screen with no parameter: nothing was chosen on a set, each set reports itself."""
    out = []
    for r in _load(name)["cells"]:
        if _headline(r):
            row = _count_row(
                technique, OTHER[r["dataset"]],
                "grid (19 cells)" if r["cell"] == "grid" else _cell_label(r["cell"]), r["renditions"],
                r["plain"], r["mimic"], (r["fixed"], r["broken"]), r["p"],
            )  # fmt: skip
            out.append({**row, "chosen on": "none (no parameter)", "reported on": r["dataset"]})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json")
    args = parser.parse_args()
    table = rows()
    for row in table:
        print(row)
    if args.json:
        Path(args.json).write_text(json.dumps({"benchmark": "night-techniques", "rows": table}, indent=2) + "\n")


if __name__ == "__main__":
    main()
