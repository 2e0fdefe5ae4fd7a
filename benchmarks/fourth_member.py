"""A fourth ``fuse`` member from another keypoint family, chosen leave-one-data-set-out (issue 21).

At night the wrong answers of ``fuse``'s members agree with each other more than the right ones
(docs/night.md, "A learned arbiter among six answers"), plausibly because two of the three members
share XFeat's features. This screen adds a member whose detector shares neither STAR's nor XFeat's.
The rule, fixed by the lead before any fused result (docs/night.md, "A fourth member from another
keypoint family"), verbatim:

    * Candidates: `fuse` plus X as a fourth member with the same fixed weight (mimic 0 for X), X in
      {`grief-sift`, `grief-surf`, `grief-brisk`, `grief-orb`} (registered presets, their defaults;
      DoG, Hessian, AGAST and FAST detectors: none shares STAR's or XFeat's).
    * On a tuning set T: drop candidates whose clean failures exceed today's fuse's on T; the fewest
      night-0.9 failures wins (tie: the lower median member cost per pair measured on T); it must
      fail strictly fewer than `fuse` at night on T, else T picks nothing.
    * Tune on Michigan (all-pairs), report on Stromovka, and the reverse: clean and night-0.9 fail %,
      pairs fixed / broken, one-sided exact McNemar ("fails less often").
    * A pick qualifies as a default candidate only if both directions pick the same X, neither fails
      more often by day on the set it is reported on, and at night one has p < 0.05 and the other is
      not worse. A default change would still need the full robustness grid and latency: NOT part of
      this screen; do not change the default; report only whether it qualifies.
    * Also reported (not chosen on): each X alone, clean and night, both sets.

"Median member cost per pair measured on T" (decided with the rule, before any result): the median
over T's clean and night-0.9 pairs together of X's ``ms`` (both images prepared and compared, one
thread), as stored by ``members``.

Today's members come from ``benchmarks/lighterglue_fuse.py members`` (stored as ``fuse`` runs them);
``members`` here adds each X, run as ``fuse:members=X,mimic=0`` (a one-member fusion, so X's estimate
is the one ``fuse`` hands its fusion), interleaved pair by pair, same conditions (clean, night 0.9,
condition seed 0), checkpointed every 10 pairs and resumed. ``screen`` fuses the stored estimates with
``night_fusion.MemoFusion`` (``FusedAligner.fuse``, STAR/BRIEF first so its bins, as today).
Failure: ``|error| > 35 px`` or no estimate (``common.is_failure``).

    python benchmarks/fourth_member.py members ../shared/data/stromovka --out /work/runs/fourth/strom
    python benchmarks/fourth_member.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/fourth/mich
    python benchmarks/fourth_member.py screen michigan=/work/runs/lgfuse/mich:/work/runs/fourth/mich \
        stromovka=/work/runs/lgfuse/strom:/work/runs/fourth/strom --json docs/results/fourth-member.json
    # the offline fusion against a real `tralign evaluate` of REAL's specs on 20 Stromovka pairs
    tralign evaluate ../shared/data/stromovka --limit 20 --condition clean --condition night --severity 0.9 -m fuse \
        -m 'fuse:members=grief-star-brief|grief-xfeat:scale=0.5;runtime=onnx|snn-xfeat|grief-sift,mimic=0|1|1|0' \
        ... (one -m per X) -o /work/runs/fourth/check-strom --threads 1 -q
    python benchmarks/fourth_member.py check /work/runs/fourth/check-strom /work/runs/lgfuse/strom:/work/runs/fourth/strom \
        --json docs/results/fourth-member-check.json
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import is_failure
from lighterglue_fuse import (
    SNN,
    STAR,
    XFEAT,
    _Timed,
    check_against_run,
    fail_pct,
    failed,
    load_stored,
    median_ms,
    pick_reports,
    qualifies,
    store_rows,
)

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
FOURTHS = ("grief-sift", "grief-surf", "grief-brisk", "grief-orb")
TODAY = (STAR, XFEAT, SNN)
#: candidate -> its members (keys of the stored rows), in fusion order
MEMBERS: dict[str, tuple[str, ...]] = {"fuse": TODAY, **{x: (*TODAY, x) for x in FOURTHS}}
#: candidate -> the spec a real ``tralign evaluate`` runs (``check``)
REAL = {
    "fuse": "fuse",
    **{x: f"fuse:members=grief-star-brief|grief-xfeat:scale=0.5;runtime=onnx|snn-xfeat|{x},mimic=0|1|1|0" for x in FOURTHS},
}


def label(candidate: str) -> str:
    return "today's fuse" if candidate == "fuse" else f"fuse + {candidate}"


def member_spec(x: str) -> str:
    return f"fuse:members={x},mimic=0"


# --- members -----------------------------------------------------------------------------------


def members(args: argparse.Namespace) -> None:
    from night_members import Images, condition_pairs

    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    for cond, pairs, folder in condition_pairs(args, CONDITIONS):
        path = folder / "members.pkl"
        stored: dict[str, Any] = pickle.loads(path.read_bytes()) if path.exists() else {}
        rows: dict[str, dict[str, Any]] = stored.setdefault("rows", {})
        for x in FOURTHS:
            rows.setdefault(x, {})
        todo = [p for p in pairs if not all(p.id in rows[x] for x in FOURTHS)]
        images = Images()
        runners = {x: _Timed(member_spec(x), images) for x in FOURTHS}
        store_rows(path, stored, todo, runners, cond)
        for x in FOURTHS:
            print(f"{cond:>10} {x:14s} fail {fail_pct(rows[x]):5.1f} %  median {median_ms(rows[x]):7.0f} ms/pair", flush=True)


# --- screen ------------------------------------------------------------------------------------

_FUSIONS: dict[str, Any] = {}


def _load_one(path: Path) -> dict[str, Any]:
    return load_stored(path, "fourth_member.py")


def rows_of(folders: tuple[Path, Path], cond: str) -> dict[str, dict[str, Any]]:
    """member key -> pair id -> stored row, today's members (first folder) and the fourths (second)."""
    today, fourth = (_load_one(f / cond / "members.pkl")["rows"] for f in folders)
    return {**{k: today[k] for k in TODAY}, **{x: fourth[x] for x in FOURTHS}}


def fused(folders: tuple[Path, Path], cond: str, candidate: str) -> dict[str, tuple[float | None, float]]:
    """pair id -> (fused shift, gt) of ``candidate`` from the stored members of one condition."""
    from night_fusion import MemoFusion, fuse_all

    rows = rows_of(folders, cond)
    common = set.intersection(*(set(rows[k]) for k in MEMBERS[candidate]))
    stored = [{pid: rows[k][pid] for pid in sorted(common)} for k in MEMBERS[candidate]]
    if candidate not in _FUSIONS:
        spec = "|".join("grief-xfeat:scale=0.5;runtime=onnx" if m == XFEAT else m for m in MEMBERS[candidate])
        _FUSIONS[candidate] = MemoFusion(members=spec)
    return {pid: (s, g) for pid, (s, g, _) in fuse_all(_FUSIONS[candidate], stored).items()}


def fused_failures(folders: tuple[Path, Path], cond: str, candidate: str) -> dict[str, bool]:
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g) in fused(folders, cond, candidate).items()}


def pick(counts: dict[str, dict[str, int]], cost_ms: dict[str, float]) -> str | None:
    """The rule (fixed before any fused result, module docstring): None when the set picks nothing."""
    today = counts["fuse"]
    eligible = [x for x in FOURTHS if counts[x]["clean"] <= today["clean"]]
    best = min(eligible, key=lambda x: (counts[x]["night-0.9"], cost_ms[x]), default=None)
    return best if best is not None and counts[best]["night-0.9"] < today["night-0.9"] else None


def cost_on(folders: tuple[Path, Path], x: str) -> float:
    """X's median ms per pair over the set's clean and night-0.9 pairs together (the rule's tie-break)."""
    return float(np.median([r["ms"] for c in CONDITIONS for r in rows_of(folders, c)[x].values()]))


def parse_sets(items: list[str]) -> dict[str, tuple[Path, Path]]:
    from common import need_folder

    out = {}
    for item in items:
        name, sep, rest = item.partition("=")
        today, colon, fourth = rest.partition(":")
        if not (sep and colon and name and today and fourth):
            raise SystemExit(f"{item!r}: expected NAME=TODAYS_MEMBERS_FOLDER:FOURTH_MEMBERS_FOLDER")
        out[name] = (need_folder(today), need_folder(fourth))
    return out


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine

    started = machine()
    sets = parse_sets(args.sets)
    flags = {n: {c: {k: fused_failures(f, c, k) for k in MEMBERS} for c in CONDITIONS} for n, f in sets.items()}
    counts = {n: {k: {c: sum(flags[n][c][k].values()) for c in CONDITIONS} for k in MEMBERS} for n in flags}
    costs = {n: {x: cost_on(f, x) for x in FOURTHS} for n, f in sets.items()}
    screen_rows = [
        {
            "dataset": n,
            "candidate": label(k),
            "members": len(MEMBERS[k]),
            "n": len(flags[n]["clean"][k]),
            **{f"{c}_fail_pct": 100.0 * counts[n][k][c] / len(flags[n][c][k]) for c in CONDITIONS},
            **{f"{c}_failures": counts[n][k][c] for c in CONDITIONS},
        }
        for n in flags
        for k in MEMBERS
    ]
    lodo_rows = pick_reports(flags, lambda tune: pick(counts[tune], costs[tune]))
    ok, why = qualifies(lodo_rows)
    member_rows = []
    for n, f in sets.items():
        for c in CONDITIONS:
            rows = rows_of(f, c)
            for k in (*TODAY, *FOURTHS):
                row = {"dataset": n, "condition": c, "member": k, "pairs": len(rows[k]), "member fail %": fail_pct(rows[k])}
                # how much the member could add: fuse's failures it alone gets right
                alone = failed(rows[k])
                row["fuse failures it gets right"] = sum(f and not alone[p] for p, f in flags[n][c]["fuse"].items())
                if k != SNN:  # the Siamese member's time is in the XFeat pass that feeds it (lighterglue_fuse.py)
                    row["ms per pair (median)"] = median_ms(rows[k])
                    row["live image + compare ms (median)"] = median_ms(rows[k], "live_ms")
                row["run"] = "this screen" if k in FOURTHS else "LighterGlue screen's"
                member_rows.append(row)
    for row in screen_rows + lodo_rows + member_rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    print(f"tie-break costs (median ms per pair): {costs}")
    print(f"default candidate: {ok} ({why})")
    extra = {"tie_break_cost_ms": costs}
    finish("fourth-member", {"rows": lodo_rows, "default_candidate": ok, "why": why, **extra}, args.json, started)
    if args.json:
        finish("fourth-member-screen", {"rows": screen_rows}, str(args.json).replace(".json", "-screen.json"), started)
        finish("fourth-member-alone", {"rows": member_rows}, str(args.json).replace(".json", "-alone.json"), started)


# --- check -------------------------------------------------------------------------------------


def check(args: argparse.Namespace) -> None:
    """The offline fusion against a real ``tralign evaluate`` run of the :data:`REAL` specs, pair by pair,
    per condition (a pair of the run in neither condition's stored members is counted missing)."""
    folders = parse_sets([f"set={args.members}"])["set"]
    check_against_run(
        args.run, REAL, lambda key, cond: fused(folders, cond, key), list(CONDITIONS), label, "fourth-member-check", args.json
    )


def main() -> None:
    from night_members import members_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="step", required=True)
    members_step(sub)
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs=2, help="NAME=TODAYS_MEMBERS_FOLDER:FOURTH_MEMBERS_FOLDER for each data set")
    s.add_argument("--json")
    c = sub.add_parser("check")
    c.add_argument("run", help="a `tralign evaluate` run folder of REAL's specs")
    c.add_argument("members", help="TODAYS_MEMBERS_FOLDER:FOURTH_MEMBERS_FOLDER of the same set")
    c.add_argument("--json")
    args = parser.parse_args()
    {"members": members, "screen": screen, "check": check}[args.step](args)


if __name__ == "__main__":
    main()
