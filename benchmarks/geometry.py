"""How much camera roll, and how far off along the path, the default ``fuse`` and its members take.

``--kind roll`` (a robot on a side slope, a camera mounted askew):

No synthetic condition of the robustness grid moves the scene; a repeating robot whose camera rolls about its optical
axis sees the taught scene rotated. This rotates each live image about its centre by an angle (the sign alternating
from pair to pair, so neither direction is favoured; bilinear, the border replicated) and runs ``fuse`` (the default
spec) and its three members (``FusedAligner.member_estimates``, as ``fuse`` runs them) on every pair with ground truth.
The map image is the image as given. Nothing is chosen here: one measurement per angle.

A control row, ``resampled``, warps the live image by half a pixel right and down with no rotation (the bilinear
resampling's blur at its largest; ``gt`` + 0.5 px), to tell roll from resampling. Beside each row, for ``fuse``: pairs
fixed and broken against the unrotated images and the one-sided exact McNemar p that it fails more often.

What the ground truth means then: the rotation keeps the centre row's horizontal shift, and moves a point ``y`` px
above or below the centre by ``-y sin(angle)`` horizontally, so the true displacements across the image span
``gt +- (height / 2) sin(angle)``: +-6.7 px at 2 degrees, +-26.8 px at 8 degrees on the 384 px high sets. A pair
fails when the answer is more than 35 px from ``gt`` (the centre row's shift) or there is none.

``--kind zoom`` (the repeating robot ahead of or behind the taught place: the odometry picks the nearest map image,
which can be up to half the map's spacing away): each live image scaled about its centre by a factor, ``f`` on one
pair and ``1 / f`` on the next (closer, farther), bilinear, the border replicated. The centre column keeps its shift;
a point ``x`` px from the centre column moves by ``(f - 1) x``, so the true displacements span ``gt +- 512 (f - 1)``
px across these 1024 px wide images (+-51 px at f = 1.1: beyond the 35 px threshold at the edges; the vote takes
the mode, where most matches are). For a scene ``D`` m away a forward offset of ``d`` m scales it by about
``D / (D - d)``: 1.05 is half a metre at 10 m. The control row and the paired columns are as for roll.

    python benchmarks/geometry.py michigan stromovka --out /work/runs/roll --json docs/results/roll.json
    python benchmarks/geometry.py michigan stromovka --kind zoom --out /work/runs/zoom --json docs/results/zoom.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, is_failure, machine, need_data
from resolution import SETS

THRESHOLD = 35.0
ANGLES = (0.0, 2.0, 4.0, 6.0, 8.0)
FACTORS = (1.0, 1.03, 1.06, 1.1, 1.15)
#: kind -> (its unit, the value with no change, the default values)
KINDS = {"roll": ("deg", 0.0, ANGLES), "zoom": ("factor", 1.0, FACTORS)}
MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5 (votes)", "snn-xfeat (curve)")


#: the control: no rotation, the live image resampled half a pixel right and down
RESAMPLED = -1.0


def warped(img: np.ndarray, kind: str, value: float) -> np.ndarray:
    """``img`` rotated by ``value`` degrees (counter-clockwise, ``roll``) or scaled by ``value`` (``zoom``) about its
    centre, same size, border replicated (:data:`RESAMPLED`: moved by half a pixel right and down instead)."""
    import cv2

    if value == KINDS[kind][1]:
        return img
    if value == RESAMPLED:
        return shifted(img, (0.5, 0.5))
    if kind == "zoom":
        from tralign.methods.fusion import zoomed  # what fuse:scales does to the live image

        return zoomed(img, value)
    h, w = img.shape[:2]
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), value, 1.0)
    return cv2.warpAffine(img, matrix, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def shifted(img: np.ndarray, shift: tuple[float, float]) -> np.ndarray:
    """``img`` moved by ``shift`` (x, y) px, same size (bilinear, border replicated); (0, 0): ``img`` itself."""
    import cv2

    if shift == (0.0, 0.0):
        return img
    matrix = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    return cv2.warpAffine(img, matrix, img.shape[1::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def run_value(name: str, kind: str, value: float, limit: int | None) -> list[dict[str, Any]]:
    """One row per pair: gt, the fused shift and each member's, at ``value`` (roll: its sign alternating by pair;
    zoom: the factor and its inverse alternating)."""
    from tralign.datasets import open_dataset
    from tralign.methods import make_method

    fuse = make_method("fuse")
    pairs = [p for p in open_dataset(DATA / name, **SETS[name]).pairs if p.gt_shift is not None][:limit]
    maps: dict[str, Any] = {}
    rows = []
    for i, pair in enumerate(pairs):
        if pair.map_image.key not in maps:
            maps[pair.map_image.key] = fuse.prepare(pair.map_image.load(color=fuse.color))
        applied = value
        if i % 2 and value != RESAMPLED:
            applied = -value if kind == "roll" else 1 / value
        live = fuse.prepare(warped(pair.live_image.load(color=fuse.color), kind, applied))
        members = fuse.member_estimates(maps[pair.map_image.key], live)
        fused = fuse.fuse(members)
        rows.append(
            {
                "pair": pair.id,
                "applied": applied,
                "gt": pair.gt_shift + (0.5 if value == RESAMPLED else 0.0),  # the half pixel moves the scene right
                "fuse": fused.shift,
                **{m: e.shift for m, e in zip(MEMBERS, members, strict=True)},
            }
        )
    return rows


def summary_row(name: str, kind: str, value: float, rows: list[dict[str, Any]], plain: list[dict[str, Any]]) -> dict[str, Any]:
    from lighterglue_fuse import mcnemar_better

    unit, unchanged, _ = KINDS[kind]
    label = f"resampled, {unchanged:g}" if value == RESAMPLED else f"{value:g}"
    out: dict[str, Any] = {"dataset": name, f"{kind} ({unit})": label, "pairs": len(rows)}
    if kind == "roll":
        spread = 0.0 if value == RESAMPLED else 192 * math.sin(math.radians(value))
        out["gt spread over the height (px)"] = round(spread, 1)
    else:
        out["gt spread over the width (px)"] = 0.0 if value == RESAMPLED else round(512 * (value - 1), 1)
    for key in ("fuse", *MEMBERS):
        fails = sum(is_failure(r[key], r["gt"], THRESHOLD) for r in rows)
        out[f"{key} failures"] = fails
        out[f"{key} fail %"] = 100.0 * fails / len(rows)
    errors = [abs(r["fuse"] - r["gt"]) for r in rows if r["fuse"] is not None]
    out["fuse median px"] = float(np.median(errors)) if errors else None
    before = {r["pair"]: is_failure(r["fuse"], r["gt"], THRESHOLD) for r in plain}
    now = {r["pair"]: is_failure(r["fuse"], r["gt"], THRESHOLD) for r in rows}
    ids = sorted(set(before) & set(now))
    # mcnemar_better(a, b) tests "b fails less often": the unrotated run fails less often than this one
    broken, fixed, p = mcnemar_better([now[i] for i in ids], [before[i] for i in ids])
    out["fuse fixed / broken vs unchanged"] = f"{fixed} / {broken}"
    out["p (fails more often)"] = p
    return out


def main() -> None:
    from tralign.evaluation.executors import set_up_evaluation_process

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", choices=sorted(SETS))
    parser.add_argument("--kind", choices=sorted(KINDS), default="roll")
    parser.add_argument("--out", type=Path, required=True, help="per set and value, the pairs' answers (resumes)")
    parser.add_argument("--values", type=float, nargs="+", help="degrees (roll) or factors (zoom); -1: the control")
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--json")
    args = parser.parse_args()
    need_data(*args.sets)
    set_up_evaluation_process(1)
    started = machine()
    args.out.mkdir(parents=True, exist_ok=True)
    _, unchanged, defaults = KINDS[args.kind]
    values = args.values or [*defaults, RESAMPLED]
    if unchanged not in values:
        raise SystemExit(f"--values must include {unchanged:g} (the rows compare with it)")
    table = []
    for name in args.sets:
        stored: dict[float, list[dict[str, Any]]] = {}
        for value in sorted(values, key=lambda v: (v != unchanged, v == RESAMPLED, v)):
            # roll's files kept their first names (no kind in them)
            stem = f"{name}-{value:g}" if args.kind == "roll" else f"{name}-{args.kind}-{value:g}"
            path = args.out / f"{stem}{'' if args.limit is None else f'-limit{args.limit}'}.json"
            if path.exists():
                rows = json.loads(path.read_text())
            else:
                t0 = time.time()
                rows = run_value(name, args.kind, value, args.limit)
                path.write_text(json.dumps(rows) + "\n")
                print(f"{name} {args.kind} {value:g}: {len(rows)} pairs in {time.time() - t0:.0f} s", flush=True)
            stored[value] = rows
            table.append(summary_row(name, args.kind, value, rows, stored[unchanged]))
            print({k: round(v, 2) if isinstance(v, float) else v for k, v in table[-1].items()}, flush=True)
    finish(args.kind, {"rows": table, "threshold_px": THRESHOLD}, args.json, started)


if __name__ == "__main__":
    main()
