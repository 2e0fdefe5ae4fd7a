"""A stricter match filter for the XFeat votes inside ``fuse`` at night, chosen leave-one-data-set-out (issue 21).

At night 0.9 most of the live image is shot noise; XFeat still describes keypoints there, and a mutual nearest
neighbour of a noise descriptor is a match at a random ``dx`` that votes like any other. The XFeat votes inside
``fuse`` reject only exact ties (GRIEF's protocol, ``ratio=1.0``) and count every match as one vote. Two options the
aligner already has thin out chance matches: Lowe's ratio test (a chance match's best and second-best neighbours
are about equally far) and ``estimator=weighted`` (each vote counted by the descriptors' cosine similarity). Neither
was measured at night (docs/learned-features.md measured ``weighted`` by day only: it tied the plain vote).
The rule, fixed and committed before any fused result (only a 2-pair smoke test of ``members`` on Stromovka had run:
every variant alone failed both of its night pairs), verbatim:

    Candidates, each in place of `grief-xfeat:scale=0.5,reference_width=1024` inside today's `fuse` (the other
    members, weights, mimic and feature sharing as today), in this order:
      C1 ratio=0.9;  C2 ratio=0.8;  C3 estimator=weighted;  C4 ratio=0.9 + estimator=weighted.
    On a tuning set T: drop candidates whose clean failures exceed today's fuse's on T; the fewest night-0.9
    failures wins (ties: the earlier candidate); it must fail strictly fewer than `fuse` at night on T, else T
    picks nothing. Tune on Michigan (all-pairs, 330), report on Stromovka (101), and the reverse: clean and
    night-0.9 failures, pairs fixed / broken, one-sided exact McNemar ("fails less often"). The pick becomes a
    default candidate only if both directions pick the same candidate, neither fails more often by day on the
    set it is reported on, and at night one has p < 0.05 and the other is not worse (lighterglue_fuse.qualifies,
    the LighterGlue screen's last sentence). A default change would then still need the robustness grid (all six
    conditions) and is not made by this screen.

Also reported, not part of the rule: each candidate alone against the XFeat votes alone, and its matches per pair.

Outcome of the first variant: negative (docs/night.md, "A stricter match filter for the XFeat votes"). OpenCV's ratio
test kept a median of 4 (Michigan) and 6 (Stromovka) of ~200 matches per pair at night 0.9: XFeat's keypoints are
dense and its descriptors are read off a 1/8 grid, so a match's second neighbour is mostly the live keypoint next to
its best one. A pilot written after those results, on 10 clean and 10 night-0.9 Michigan pairs (every 33rd), counted
the mutual matches within 20 px of the truth: with the second neighbour sought more than 16 network-input px (two
cells) from the best, a test at 0.9 keeps 58 % of those and 26 % of the others at night (plainly: 7 % and 2 %),
81 % / 60 % by day. That pilot chose the 16 px (over 8 and 24) on Michigan, so Michigan's rows of the second variant
are not out of sample for the radius. The second variant (``--variant apart``, option ``ratio_apart``), its rule
the first's verbatim with these candidates, in this order, fixed and committed before any run of them:

      S1 ratio=0.95,ratio_apart=16;  S2 ratio=0.9,ratio_apart=16;  S3 ratio=0.85,ratio_apart=16.

``members`` stores, per condition (clean, night 0.9, condition seed 0), each candidate and today's XFeat votes
(C0, a control: it must reproduce the LighterGlue screen's stored XFeat votes) as one-member fusions
(``fuse:members=...;runtime=onnx,mimic=1``, as the guided screen stored its member), interleaved pair by pair and
checkpointed every 10 pairs. ``screen`` fuses them with today's stored STAR/BRIEF and Siamese members
(``night_fusion.MemoFusion``). Failure: ``|error| > 35 px`` or no estimate.

    python benchmarks/xfeat_ratio.py members ../shared/data/stromovka --out /work/runs/ratio/strom
    python benchmarks/xfeat_ratio.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/ratio/mich
    python benchmarks/xfeat_ratio.py screen michigan=/work/runs/lgfuse/mich:/work/runs/ratio/mich \\
        stromovka=/work/runs/lgfuse/strom:/work/runs/ratio/strom --json docs/results/xfeat-ratio.json  # and -alone.json
    # the offline fusion against a real `tralign evaluate` of the candidates on 20 Stromovka pairs
    tralign evaluate ../shared/data/stromovka --limit 20 --condition clean --condition night --severity 0.9 -m fuse \\
        $(for c in C1 C2 C3 C4; do printf -- "-m %s " "$(python benchmarks/xfeat_ratio.py specs $c)"; done) \\
        -o /work/runs/ratio/check-strom --threads 1 -q
    python benchmarks/xfeat_ratio.py check /work/runs/ratio/check-strom /work/runs/lgfuse/strom:/work/runs/ratio/strom \\
        --json docs/results/xfeat-ratio-check.json
    # the second variant: the same four steps with --variant apart (members into the same folders; screen JSON
    # docs/results/xfeat-ratio-apart.json; its check run /work/runs/ratio/check-apart-strom of S1 S2 S3)
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import is_failure
from guided_member import _fusion_member, compared, parse_sets, rows_of
from lighterglue_fuse import (
    SNN,
    STAR,
    XFEAT,
    _Timed,
    check_against_run,
    fail_pct,
    failed,
    median_ms,
    pick_reports,
    qualifies,
    store_rows,
)

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
_BASE = "grief-xfeat:scale=0.5,reference_width=1024"
#: candidate -> the options it adds to the XFeat votes (C0: today's, the control)
OPTIONS = {
    "C0": "",
    "C1": "ratio=0.9",
    "C2": "ratio=0.8",
    "C3": "estimator=weighted",
    "C4": "ratio=0.9,estimator=weighted",
    "S1": "ratio=0.95,ratio_apart=16",
    "S2": "ratio=0.9,ratio_apart=16",
    "S3": "ratio=0.85,ratio_apart=16",
}
#: variant -> its candidates in the rule's order (the control C0 is stored with the first)
VARIANTS = {"first": ("C1", "C2", "C3", "C4"), "apart": ("S1", "S2", "S3")}
#: candidate -> its stored member key
KEYS = {c: _BASE + (f",{o}" if o else "") for c, o in OPTIONS.items()}
_DEFAULT_MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5;reference_width=1024", "snn-xfeat:window_share=0.375")


def _member(candidate: str) -> str:
    """The candidate's XFeat votes as a ``fuse`` member (``;`` between a member's options)."""
    return KEYS[candidate].replace(",", ";")


def stored_spec(candidate: str) -> str:
    """How ``members`` runs a candidate: a one-member fusion through onnxruntime, as ``fuse`` runs the XFeat votes."""
    return f"fuse:members={_member(candidate)};runtime=onnx,mimic=1"


def real_spec(candidate: str) -> str:
    """The candidate as ``tralign evaluate`` runs it (``fuse`` gives only its default members onnxruntime)."""
    if candidate == "fuse":
        return "fuse"
    star, _, snn = _DEFAULT_MEMBERS
    return f"fuse:xfeat_runtime=onnx,members={star}|{_member(candidate)}|{snn},mimic=0|1|1"


def _fusion_members(candidate: str) -> tuple[str, ...]:
    """The stored member keys a candidate fuses, in fusion order (``fuse``: today's three)."""
    return (STAR, XFEAT if candidate == "fuse" else KEYS[candidate], SNN)


# --- members -----------------------------------------------------------------------------------


def members(args: argparse.Namespace) -> None:
    from night_members import Images, condition_pairs

    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    for cond, pairs, folder in condition_pairs(args, CONDITIONS):
        path = folder / "members.pkl"
        stored: dict[str, Any] = pickle.loads(path.read_bytes()) if path.exists() else {}
        stored_now = ("C0", *VARIANTS["first"]) if args.variant == "first" else VARIANTS[args.variant]
        rows = {KEYS[c]: stored.setdefault("rows", {}).setdefault(KEYS[c], {}) for c in stored_now}
        todo = [p for p in pairs if not all(p.id in r for r in rows.values())]
        images = Images()
        store_rows(path, stored, todo, {KEYS[c]: _Timed(stored_spec(c), images) for c in stored_now}, cond)
        for key, r in rows.items():
            print(f"{cond:>10} {key:50s} fail {fail_pct(r):5.1f} %  median {median_ms(r):7.0f} ms/pair", flush=True)


# --- screen ------------------------------------------------------------------------------------

_FUSIONS: dict[str, Any] = {}


def fused(folders: tuple[Path, ...], cond: str, candidate: str) -> dict[str, tuple[float | None, float]]:
    """pair id -> (fused shift, gt) of ``candidate`` from the stored members of one condition."""
    from night_fusion import MemoFusion, fuse_all

    rows = rows_of(folders, cond)
    keys = _fusion_members(candidate)
    common = sorted(set.intersection(*(set(rows[k]) for k in keys)))
    stored = [{pid: rows[k][pid] for pid in common} for k in keys]
    if candidate not in _FUSIONS:
        _FUSIONS[candidate] = MemoFusion(members="|".join(_fusion_member(k) for k in keys))
    return {pid: (s, g) for pid, (s, g, _) in fuse_all(_FUSIONS[candidate], stored).items()}


def fused_failures(folders: tuple[Path, ...], cond: str, candidate: str) -> dict[str, bool]:
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g) in fused(folders, cond, candidate).items()}


def pick(counts: dict[str, dict[str, int]], order: tuple[str, ...]) -> str | None:
    """The rule (module docstring) among ``order``: None when the set picks nothing."""
    today = counts["fuse"]
    eligible = [c for c in order if counts[c]["clean"] <= today["clean"]]
    best = min(eligible, key=lambda c: (counts[c]["night-0.9"], order.index(c)), default=None)
    return best if best is not None and counts[best]["night-0.9"] < today["night-0.9"] else None


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine

    started = machine()
    sets = parse_sets(args.sets)
    order = VARIANTS[args.variant]
    candidates = ("fuse", *order)
    flags = {n: {c: {k: fused_failures(f, c, k) for k in candidates} for c in CONDITIONS} for n, f in sets.items()}
    counts = {n: {k: {c: sum(flags[n][c][k].values()) for c in CONDITIONS} for k in candidates} for n in flags}
    screen_rows = []
    for n in flags:
        for c in CONDITIONS:
            for k in candidates:
                cmp = compared(flags[n][c]["fuse"], flags[n][c][k])
                screen_rows.append(
                    {
                        "dataset": n,
                        "condition": c,
                        "candidate": "today's fuse" if k == "fuse" else f"{k}: {OPTIONS[k]}",
                        "n": cmp["n"],
                        "failures": cmp["failures"],
                        "fail_pct": 100.0 * cmp["failures"] / cmp["n"],
                        "failures_fuse": cmp["failures_base"],
                        "fixed": cmp["fixed"],
                        "broken": cmp["broken"],
                        "p_better": cmp["p_better"],
                    }
                )
    lodo_rows = pick_reports(flags, lambda tune: pick(counts[tune], order))
    ok, why = qualifies(lodo_rows)
    alone_rows = []
    for n, f in sets.items():
        for c in CONDITIONS:
            rows = rows_of(f, c)
            base = failed(rows[XFEAT])
            # the control: today's XFeat votes stored again must give the LighterGlue screen's shifts
            control = [pid for pid in rows[KEYS["C0"]] if rows[KEYS["C0"]][pid]["shift"] != rows[XFEAT][pid]["shift"]]
            for k in ("C0", *order):
                r = rows[KEYS[k]]
                cmp = compared(base, failed(r))
                alone_rows.append(
                    {
                        "dataset": n,
                        "condition": c,
                        "member": KEYS[k],
                        "n": cmp["n"],
                        "failures": cmp["failures"],
                        "fail_pct": 100.0 * cmp["failures"] / cmp["n"],
                        "fixed vs today's": cmp["fixed"],
                        "broken vs today's": cmp["broken"],
                        "p_better vs today's": cmp["p_better"],
                        "matches per pair (median)": _median([v["n_matches"] or 0 for v in r.values()]),
                        "ms per pair (median)": median_ms(r),
                        "control: shifts unlike the stored XFeat votes": len(control) if k == "C0" else None,
                    }
                )
    for row in screen_rows + lodo_rows + alone_rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    print(f"default candidate: {ok} ({why})")
    name = "xfeat-ratio" if args.variant == "first" else f"xfeat-ratio-{args.variant}"
    finish(name, {"rows": lodo_rows, "default_candidate": ok, "why": why}, args.json, started)
    if args.json:
        finish(f"{name}-screen", {"rows": screen_rows}, str(args.json).replace(".json", "-screen.json"), started)
        finish(f"{name}-alone", {"rows": alone_rows}, str(args.json).replace(".json", "-alone.json"), started)


def _median(values: list[float]) -> float:
    import numpy as np

    return float(np.median(values)) if values else float("nan")


# --- check -------------------------------------------------------------------------------------


def check(args: argparse.Namespace) -> None:
    """The offline fusion against a real ``tralign evaluate`` run of :func:`real_spec`, pair by pair."""
    folders = parse_sets([f"set={args.members}"])["set"]
    candidates = ("fuse", *VARIANTS[args.variant])
    check_against_run(
        args.run,
        {k: real_spec(k) for k in candidates},
        lambda key, cond: fused(folders, cond, key),
        list(CONDITIONS),
        lambda k: "today's fuse" if k == "fuse" else f"{k}: {OPTIONS[k]}",
        "xfeat-ratio-check" if args.variant == "first" else f"xfeat-ratio-{args.variant}-check",
        args.json,
    )


def main() -> None:
    from night_members import members_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="step", required=True)
    m = members_step(sub)
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs=2, help="NAME=TODAYS_MEMBERS_FOLDER:CANDIDATES_FOLDER for each data set")
    s.add_argument("--json")
    c = sub.add_parser("check")
    c.add_argument("run", help="a `tralign evaluate` run folder of the candidates' specs")
    c.add_argument("members", help="TODAYS_MEMBERS_FOLDER:CANDIDATES_FOLDER of the same set")
    c.add_argument("--json")
    p = sub.add_parser("specs", help="print a candidate's spec as `check` expects it in the run")
    p.add_argument("candidate", choices=["fuse", *OPTIONS])
    for step in (m, s, c):
        step.add_argument("--variant", choices=sorted(VARIANTS), default="first")
    args = parser.parse_args()
    if args.step == "specs":
        print(real_spec(args.candidate))
        return
    {"members": members, "screen": screen, "check": check}[args.step](args)


if __name__ == "__main__":
    main()
