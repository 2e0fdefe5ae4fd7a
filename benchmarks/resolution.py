"""The default ``fuse``, its members and ``ncc`` on the two data sets rendered at other camera widths.

Both annotated sets are 1024 px wide; a robot's camera may not be. Each image (map and live) is
downscaled to ``--width`` px wide with ``cv2.INTER_AREA``, aspect kept, and the ground truth is
scaled by the same factor ``f = width / native width``; a pair fails when it has no estimate or
``|shift - f * gt| > 35 f`` px, i.e. more than 35 px of the native width. Errors are reported in
native px (divided by ``f``), so the widths compare directly. At the native width nothing is
resized. tralign has no resizing condition (``tralign.datasets.conditions`` renders the live image
only and keeps its size), so the resizing is done here.

The members are read as ``fuse`` runs them (``Estimate.info["members"]``), not run alone:
inside ``fuse`` the Siamese member takes the features of the keypoint member's XFeat pass
(``tralign.methods.fuse_stages.SharedXFeat``). ``snn-xfeat`` alone is measured too, to show what
that sharing changes at other widths.

Change C (written down and committed before the changed code ran on the sets; the diagnosis numbers in
docs/fusion-confidence.md, ``grief-star-brief`` 11 -> 33 Michigan failures at 512 px, were known then): the
feature aligners get the option ``reference_width`` (none by default: unchanged). With it set, the image is resized
to ``reference_width`` px wide (``cv2.INTER_AREA`` down, ``cv2.INTER_LINEAR`` up, aspect kept) before detection and
description; keypoints and the shift are mapped back to pixels of the image as given, and ``max_dy``, ``bin_width``
and ``vote_range`` are in reference pixels. ``fuse``'s default first member would become
``grief-star-brief:reference_width=1024``. Kept only if every estimate of ``fuse`` and its members is the same at
1024 px on both sets (pair by pair, ``--identical``) and at 512 and at 640 px ``fuse`` fails no more often than
the current default on both sets and less often on at least one; otherwise C stays an option only.
Measured: identical at 1024 px on both sets; ``fuse`` failed 1 / 1 instead of 4 / 4 Michigan pairs at 512 / 640 px
but 9 / 10 instead of 9 / 9 Stromovka pairs, so C is an option and the default is unchanged.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/resolution.py --rows /tmp/res-c \
        -m fuse --label "fuse (A+B)" --label "fuse (A+B+C)" --identical "fuse (A+B)" "fuse (A+B+C)" \
        -m "fuse:members=grief-star-brief:reference_width=1024|grief-xfeat:scale=0.5;reference_width=1024|snn-xfeat,\
mimic=0|1|1,xfeat_runtime=onnx" --json docs/results/resolution-c.json

Per-pair answers go to ``ROWS/<set>-<width>-<slug>.json`` (an existing file is kept, so a run
resumes per set, width and method); the summary goes to ``--json``.

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/resolution.py --rows /work/runs/resolution \
        --json docs/results/resolution.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import statistics
import time
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from common import DATA, error_or_inf, machine, need_data, no_estimate

from tralign.datasets import open_dataset
from tralign.evaluation.executors import set_up_evaluation_process
from tralign.methods import make_method

THRESHOLD = 35.0  # px of the native (1024 px) width: GRIEF's protocol
REFERENCE_WIDTH = 1024
SETS = {"michigan": {"protocol": "all-pairs"}, "stromovka": {}}


def at_width(spec: str, width: int) -> str:
    """``spec`` with each ``{V*w}`` replaced by ``V * width / 1024`` and each ``{V/w}`` by ``V * 1024 / width``:
    a parameter relative to the 1024 px reference width (``grief-star-brief:max_dy={100*w}``: 50 at 512 px;
    ``grief-xfeat:scale={0.5/w}``: 1 at 512 px, the network's input 512 px wide at every width)."""

    def value(m: re.Match[str]) -> str:
        ratio = width / REFERENCE_WIDTH if m[2] == "*" else REFERENCE_WIDTH / width
        return f"{float(m[1]) * ratio:g}"

    return re.sub(r"\{(\d+(?:\.\d+)?)([*/])w\}", value, spec)


def slug(spec: str) -> str:
    return hashlib.sha1(spec.encode()).hexdigest()[:10]


def resized(img: np.ndarray, width: int) -> np.ndarray:
    """``img`` ``width`` px wide (INTER_AREA, aspect kept); the image itself at its own width."""
    h, w = img.shape[:2]
    if width == w:
        return img
    return cv2.resize(img, (width, max(1, round(h * width / w))), interpolation=cv2.INTER_AREA)


def run_spec(spec: str, pairs: list[Any], width: int) -> dict[str, Any]:
    aligner = make_method(spec)
    prepared: dict[str, Any] = {}
    factors: dict[str, float] = {}

    def prep(ref: Any) -> Any:
        if ref.key not in prepared:
            img = ref.load(color=aligner.color)
            factors[ref.key] = width / img.shape[1]
            prepared[ref.key] = aligner.prepare(resized(img, width))
        return prepared[ref.key]

    rows = {}
    for pair in pairs:
        est = aligner.compare(prep(pair.map_image), prep(pair.live_image))
        factor = factors[pair.map_image.key]
        if factors[pair.live_image.key] != factor:
            raise SystemExit(f"{pair.id}: map and live images differ in width")
        row: dict[str, Any] = {"shift": est.shift, "reason": est.reason, "gt": pair.gt_shift * factor, "factor": factor}
        if "members" in est.info:
            row["members"] = {s: {"shift": m[0], "reason": m[2]} for s, m in est.info["members"].items()}
        rows[pair.id] = row
    return {"spec": spec, "width": width, "rows": rows}


def stored(path: Path, compute: Any) -> dict[str, Any]:
    """The rows in ``path``, computed by ``compute()`` (timed, written atomically) the first time: a re-run resumes."""
    if not path.exists():
        start = time.time()
        result = compute()
        result["seconds"] = round(time.time() - start, 1)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(result))
        tmp.replace(path)
    return json.loads(path.read_text())


def score(answers: list[tuple[float | None, float, float]]) -> dict[str, Any]:
    """``(shift, scaled gt, factor)`` per pair -> failures (no estimate or > 35 native px) and the
    median |error| in native px over the pairs with an estimate."""
    native = [error_or_inf(s, gt) / f for s, gt, f in answers]  # no estimate: inf, a failure
    errors = [e for e in native if np.isfinite(e)]
    fails = sum(1 for e in native if e > THRESHOLD)
    return {
        "n": len(answers),
        "fails": fails,
        "fail_pct": round(100.0 * fails / len(answers), 2),
        "no_estimate": sum(1 for s, _, _ in answers if no_estimate(s)),
        "median_px": round(float(statistics.median(errors)), 2) if errors else None,
    }


def summarise(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    rows = result["rows"].values()
    out = {result["spec"]: score([(r["shift"], r["gt"], r["factor"]) for r in rows])}
    first = next(iter(result["rows"].values()), {})
    if "members" in first:
        # the members' specs as fuse builds them, without the runtime it adds (grief-xfeat:scale=0.5,runtime=onnx)
        for i, member in enumerate(first["members"]):
            name = f"{member.replace(',runtime=onnx', '')} (in {result['spec']})"
            out[name] = score([(list(r["members"].values())[i]["shift"], r["gt"], r["factor"]) for r in rows])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--widths", type=int, nargs="+", default=[512, 640, 1024])
    parser.add_argument(
        "-m",
        "--method",
        action="append",
        default=None,
        help="default: fuse, ncc, snn-xfeat; {V*w}: V * width / 1024, {V/w}: V * 1024 / width",
    )
    parser.add_argument("--label", action="append", default=None, help="a name for each --method in the tables, in order")
    parser.add_argument(
        "--identical",
        nargs=2,
        action="append",
        default=[],
        metavar=("LABEL", "LABEL"),
        help="compare two methods' estimates (and their members', in order) pair by pair at 1024 px",
    )
    parser.add_argument("--sets", nargs="+", default=list(SETS))
    parser.add_argument("--rows", type=Path, required=True, help="folder of per-pair answers (resumes)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--limit", type=int, default=None)
    args = parser.parse_args()
    methods = args.method or ["fuse", "ncc", "snn-xfeat"]
    labels = dict(zip(methods, args.label or methods, strict=True))
    need_data(*args.sets)
    set_up_evaluation_process(1)
    args.rows.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {"machine": machine(), "threshold_native_px": THRESHOLD, "widths": args.widths, "long": []}
    results: dict[tuple[str, int, str], dict[str, Any]] = {}
    for name in args.sets:
        pairs = [p for p in open_dataset(DATA / name, **SETS[name]).pairs if p.gt_shift is not None][: args.limit]
        for width in args.widths:
            for spec in methods:
                concrete = at_width(spec, width)
                path = args.rows / f"{name}-{width}-{slug(concrete)}.json"
                result = stored(path, partial(run_spec, concrete, pairs, width))
                result["spec"] = labels[spec]
                results[name, width, labels[spec]] = result
                for method, numbers in summarise(result).items():
                    report["long"].append({"set": name, "width": width, "method": method, **numbers})
                    print(
                        f"{name:>9} {width:>5} {method:<40} fail {numbers['fail_pct']:6.2f} % "
                        f"({numbers['fails']}/{numbers['n']}) median {numbers['median_px']} px",
                        flush=True,
                    )
    report["identical_at_native"] = identical_at(results, args.sets, REFERENCE_WIDTH, args.identical)
    for entry in report["identical_at_native"]:
        print(f"{entry['set']:>9} 1024 {entry['methods']}: {entry['pairs']} pairs, {len(entry['differ'])} differ", flush=True)
    report["machine"]["load_average_after"] = machine()["load_average"]
    report["methods"] = {label: spec for spec, label in labels.items()}
    report["rows"] = wide(report["long"])
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


def identical_at(
    results: dict[tuple[Any, ...], dict[str, Any]], sets: list[str], view: Any, identical: Any
) -> list[dict[str, Any]]:
    """For each ``(a, b)`` of ``identical`` and each set with both at ``view``: :func:`differences` of their results
    (``results[set, view, label]``), for the report's ``identical_at_native``."""
    return [
        {"set": name, "methods": [a, b], **differences(results[name, view, a], results[name, view, b])}
        for a, b in identical
        for name in sets
        if (name, view, a) in results and (name, view, b) in results
    ]


def differences(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The pairs where two runs' estimates differ (the method's, or a member's in order: the same float or both
    none), so a change meant to be a no-op at the native width is checked pair by pair."""

    def answers(row: dict[str, Any]) -> list[float | None]:
        return [row["shift"], *(m["shift"] for m in row.get("members", {}).values())]

    if a["rows"].keys() != b["rows"].keys():
        raise SystemExit("--identical: the two runs hold different pairs")
    differ = [pair for pair in a["rows"] if answers(a["rows"][pair]) != answers(b["rows"][pair])]
    return {"pairs": len(a["rows"]), "differ": differ}


def wide(long: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per set and method: failures (count, %) and median error (native px) per width."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for entry in long:
        row = rows.setdefault((entry["set"], entry["method"]), {"set": entry["set"], "method": entry["method"]})
        row["pairs"] = entry["n"]
        w = entry["width"]
        row[f"fails_{w}"], row[f"fail_pct_{w}"], row[f"median_px_{w}"] = entry["fails"], entry["fail_pct"], entry["median_px"]
    return list(rows.values())


if __name__ == "__main__":
    main()
