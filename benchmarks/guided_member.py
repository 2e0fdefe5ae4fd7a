"""Map-guided dense matching for the XFeat votes, alone and inside ``fuse`` (issue 21).

``grief-xfeat-guided`` (``tralign.methods.xfeat_guided``) detects XFeat keypoints on the map image
only and lets each find its match in the live image's dense XFeat descriptor map. The method and the
keep rule were fixed in that module's docstring and committed (3f7fa84) before any run on the data
sets; the rule, verbatim:

    Measured on both sets, clean and night 0.9 (Michigan all-pairs 330, Stromovka reference 101),
    (1) the member alone against ``grief-xfeat:scale=0.5,reference_width=1024`` alone; (2) inside
    ``fuse``: R = this member in place of the XFeat votes, A = this member as a fourth member, equal
    weight. A candidate would change the default only if on BOTH sets its clean failures are <=
    ``fuse``'s (2 / 7) and its night-0.9 failures < ``fuse``'s (12 / 20); otherwise it stays an option
    (this preset) and the docs say so. There is no parameter to choose, so both sets are report sets.
    Reported: failures, pairs fixed / broken and the one-sided exact McNemar p against ``fuse``, per
    set and condition.

Today's members come from ``benchmarks/lighterglue_fuse.py members`` (stored as ``fuse`` runs them:
``grief-xfeat:scale=0.5`` through onnxruntime, the same network input as ``reference_width=1024`` on
these 1024 px wide images; ``snn-xfeat`` from its features, identical to ``window_share=0.375`` at
1024x384, docs/fusion-confidence.md). ``members`` here adds the guided member, run as
``fuse:members=GUIDED,mimic=1`` (a one-member fusion: the estimate ``fuse`` hands its fusion, mimic as
the XFeat votes have it; its gate never opens on a clean or night image), same conditions (clean,
night 0.9, condition seed 0), checkpointed every 10 pairs and resumed. ``screen`` fuses the stored
estimates with ``night_fusion.MemoFusion`` (``FusedAligner.fuse``, STAR/BRIEF first so its bins, as
today). Failure: ``|error| > 35 px`` or no estimate (``common.is_failure``).

    python benchmarks/guided_member.py members ../shared/data/stromovka --out /work/runs/guided/strom
    python benchmarks/guided_member.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/guided/mich
    python benchmarks/guided_member.py screen michigan=/work/runs/lgfuse/mich:/work/runs/guided/mich \\
        stromovka=/work/runs/lgfuse/strom:/work/runs/guided/strom --json docs/results/guided.json  # and -alone.json
    # (re-screened since with :/work/runs/guided2/mich and :/work/runs/guided2/strom appended to the two sets: Stromovka's
    # night members stored again, below)
    # the offline fusion against a real `tralign evaluate` of REAL's specs on 20 Stromovka pairs
    tralign evaluate ../shared/data/stromovka --limit 20 --condition clean --condition night --severity 0.9 -m fuse \\
        -m "$(python benchmarks/guided_member.py specs R)" -m "$(python benchmarks/guided_member.py specs A)" \\
        -o /work/runs/guided/check-strom --threads 1 -q
    python benchmarks/guided_member.py check /work/runs/guided/check-strom /work/runs/lgfuse/strom:/work/runs/guided/strom \\
        --json docs/results/guided-check.json

The second variant, ``mutual=true`` (the dense mutual check, defined with its keep rule, the first's, in
``tralign.methods.xfeat_guided``'s docstring and committed, 11f2240, before any run of it): ``--variant mutual``
stores it under :data:`GUIDED_M` and screens R' / A' (:data:`MEMBERS`). Beside the rule, not part of it,
``--conditions`` with ``--today`` also stores today's members (as ``lighterglue_fuse.py members`` runs them) of the
other four conditions at 0.9, and ``screen --beside`` reports each candidate's failures there.

    python benchmarks/guided_member.py members ../shared/data/stromovka --variant mutual --out /work/runs/guided2/strom
    # Stromovka's night members stored again with Estimate.evidence_only kept (night_members.compact before 856ad06
    # dropped it; none of the other three stored conditions has such a row)
    python benchmarks/guided_member.py members ../shared/data/stromovka --variant mutual --today --conditions night-0.9 \\
        --out /work/runs/guided2/strom
    python benchmarks/guided_member.py members ../shared/data/michigan --protocol all-pairs --variant mutual \\
        --out /work/runs/guided2/mich
    python benchmarks/guided_member.py screen --variant mutual \\
        michigan=/work/runs/lgfuse/mich:/work/runs/guided/mich:/work/runs/guided2/mich \\
        stromovka=/work/runs/lgfuse/strom:/work/runs/guided/strom:/work/runs/guided2/strom --json docs/results/guided-mutual.json
    python benchmarks/guided_member.py members ../shared/data/stromovka --variant mutual --today \\
        --conditions transition-0.9 fog-0.9 motion-blur-0.9 glare-0.9 --out /work/runs/guided2/strom  # and Michigan
    python benchmarks/guided_member.py screen michigan=/work/runs/guided2/mich:/work/runs/guided2/mich \\
        stromovka=/work/runs/guided2/strom:/work/runs/guided2/strom --variant mutual \\
        --beside transition-0.9 fog-0.9 motion-blur-0.9 glare-0.9 --json docs/results/guided-mutual-beside.json
    tralign evaluate ../shared/data/stromovka --limit 20 --condition clean --condition night --severity 0.9 -m fuse \\
        -m "$(python benchmarks/guided_member.py specs "R'")" -m "$(python benchmarks/guided_member.py specs "A'")" \\
        -o /work/runs/guided2/check-strom --threads 1 -q
    python benchmarks/guided_member.py check /work/runs/guided2/check-strom \\
        /work/runs/lgfuse/strom:/work/runs/guided2/strom --json docs/results/guided-mutual-check.json
    # the same check where mimic's gate opens (glare) and under motion blur, today's members from --today
    tralign evaluate ../shared/data/stromovka --limit 20 --condition glare --condition motion-blur --severity 0.9 -m fuse \\
        -m "$(python benchmarks/guided_member.py specs "R'")" -m "$(python benchmarks/guided_member.py specs "A'")" \\
        -o /work/runs/guided2/check-beside-strom --threads 1 -q
    python benchmarks/guided_member.py check /work/runs/guided2/check-beside-strom \\
        /work/runs/guided2/strom:/work/runs/guided2/strom --conditions glare-0.9 motion-blur-0.9 \\
        --json docs/results/guided-mutual-check-beside.json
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
    PAIR_SPEC,
    SNN,
    STAR,
    XFEAT,
    _Timed,
    check_against_run,
    fail_pct,
    failed,
    load_stored,
    mcnemar_better,
    median_ms,
    store_rows,
)

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
GUIDED = "grief-xfeat-guided:scale=0.5,reference_width=1024"
#: how the stored guided member runs: as inside ``fuse`` (onnxruntime, which ``fuse`` gives every grief-xfeat* member)
GUIDED_SPEC = "fuse:members=grief-xfeat-guided:scale=0.5;reference_width=1024;runtime=onnx,mimic=1"
#: the second variant (the dense mutual check), stored and run the same way
GUIDED_M = f"{GUIDED},mutual=true"
GUIDED_M_SPEC = "fuse:members=grief-xfeat-guided:scale=0.5;reference_width=1024;runtime=onnx;mutual=true,mimic=1"
STORED = {"plain": (GUIDED, GUIDED_SPEC), "mutual": (GUIDED_M, GUIDED_M_SPEC)}
TODAY = (STAR, XFEAT, SNN)
#: candidate -> its members (keys of the stored rows), in fusion order
MEMBERS: dict[str, tuple[str, ...]] = {
    "fuse": TODAY,
    "R": (STAR, GUIDED, SNN),
    "A": (*TODAY, GUIDED),
    "R'": (STAR, GUIDED_M, SNN),
    "A'": (*TODAY, GUIDED_M),
}
#: variant -> the candidates its screen fuses (today's fuse first: the base of every comparison)
CANDIDATES = {"plain": ("fuse", "R", "A"), "mutual": ("fuse", "R'", "A'")}
_DEFAULT_MEMBERS = "grief-star-brief|grief-xfeat:scale=0.5;reference_width=1024|snn-xfeat:window_share=0.375"
_GUIDED_MEMBER = "grief-xfeat-guided:scale=0.5;reference_width=1024"
_GUIDED_M_MEMBER = f"{_GUIDED_MEMBER};mutual=true"
#: candidate -> the spec a real ``tralign evaluate`` runs (``check``); fuse gives the grief-xfeat* members onnxruntime
#: only as its default, so the others name it
REAL = {
    "fuse": "fuse",
    "R": f"fuse:xfeat_runtime=onnx,members=grief-star-brief|{_GUIDED_MEMBER}|snn-xfeat:window_share=0.375,mimic=0|1|1",
    "A": f"fuse:xfeat_runtime=onnx,members={_DEFAULT_MEMBERS}|{_GUIDED_MEMBER},mimic=0|1|1|1",
    "R'": f"fuse:xfeat_runtime=onnx,members=grief-star-brief|{_GUIDED_M_MEMBER}|snn-xfeat:window_share=0.375,mimic=0|1|1",
    "A'": f"fuse:xfeat_runtime=onnx,members={_DEFAULT_MEMBERS}|{_GUIDED_M_MEMBER},mimic=0|1|1|1",
}
LABELS = {
    "fuse": "today's fuse",
    "R": "R: grief-xfeat replaced by grief-xfeat-guided",
    "A": "A: fuse + grief-xfeat-guided",
    "R'": "R': grief-xfeat replaced by grief-xfeat-guided:mutual=true",
    "A'": "A': fuse + grief-xfeat-guided:mutual=true",
}


def _fusion_member(key: str) -> str:
    """A stored member's key as ``MemoFusion`` takes it (only the feature members' bins and classes matter there)."""
    if key == XFEAT:
        return "grief-xfeat:scale=0.5;runtime=onnx"
    return key.replace(",", ";")


# --- members -----------------------------------------------------------------------------------


def members(args: argparse.Namespace) -> None:
    from night_members import Images, condition_pairs

    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    key, spec = STORED[args.variant]
    for cond, pairs, folder in condition_pairs(args, args.conditions):
        path = folder / "members.pkl"
        stored: dict[str, Any] = pickle.loads(path.read_bytes()) if path.exists() else {}
        keys = (key, *TODAY) if args.today else (key,)
        rows = {k: stored.setdefault("rows", {}).setdefault(k, {}) for k in keys}
        todo = [p for p in pairs if not all(p.id in rows[k] for k in keys)]
        images = Images()
        # today's members as lighterglue_fuse.py members stores them: STAR/BRIEF alone, the XFeat pair as a fusion
        runners = {
            key: _Timed(spec, images),
            **({STAR: _Timed(STAR, images), "pair": _Timed(PAIR_SPEC, images)} if args.today else {}),
        }
        store_rows(path, stored, todo, runners, cond)
        for k in keys:
            print(f"{cond:>15} {k} fail {fail_pct(rows[k]):5.1f} %  median {median_ms(rows[k]):7.0f} ms/pair", flush=True)


# --- screen ------------------------------------------------------------------------------------

_FUSIONS: dict[str, Any] = {}


def _load_one(path: Path) -> dict[str, Any]:
    return load_stored(path, "guided_member.py")


def rows_of(folders: tuple[Path, ...], cond: str) -> dict[str, dict[str, Any]]:
    """member key -> pair id -> stored row: today's members from the first folder, the guided members from the
    others (a later folder's key replaces an earlier one's)."""
    today = _load_one(folders[0] / cond / "members.pkl")["rows"]
    out = {k: today[k] for k in TODAY}
    for folder in folders[1:]:
        out.update(_load_one(folder / cond / "members.pkl")["rows"])
    return out


def sources(folders: tuple[Path, ...], cond: str) -> dict[str, Path]:
    """member key -> the folder :func:`rows_of` takes its rows from."""
    out = dict.fromkeys(TODAY, folders[0])
    for folder in folders[1:]:
        out.update(dict.fromkeys(_load_one(folder / cond / "members.pkl")["rows"], folder))
    return out


def _run_label(key: str, guided_key: str, source: Path, folders: tuple[Path, ...]) -> str:
    if key == XFEAT:
        return "LighterGlue screen's" if source == folders[0] else f"stored again ({source})"
    return "this screen" if key == guided_key else "first variant's"


def fused(folders: tuple[Path, ...], cond: str, candidate: str) -> dict[str, tuple[float | None, float]]:
    """pair id -> (fused shift, gt) of ``candidate`` from the stored members of one condition."""
    from night_fusion import MemoFusion, fuse_all

    rows = rows_of(folders, cond)
    common = set.intersection(*(set(rows[k]) for k in MEMBERS[candidate]))
    stored = [{pid: rows[k][pid] for pid in sorted(common)} for k in MEMBERS[candidate]]
    if candidate not in _FUSIONS:
        _FUSIONS[candidate] = MemoFusion(members="|".join(_fusion_member(m) for m in MEMBERS[candidate]))
    return {pid: (s, g) for pid, (s, g, _) in fuse_all(_FUSIONS[candidate], stored).items()}


def fused_failures(folders: tuple[Path, ...], cond: str, candidate: str) -> dict[str, bool]:
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g) in fused(folders, cond, candidate).items()}


def keeps(counts: dict[str, dict[str, dict[str, int]]], candidate: str) -> bool:
    """The keep rule (fixed before any run, module docstring): on every set clean failures <= fuse's and
    night-0.9 failures < fuse's."""
    return all(
        c[candidate]["clean"] <= c["fuse"]["clean"] and c[candidate]["night-0.9"] < c["fuse"]["night-0.9"]
        for c in counts.values()
    )


def parse_sets(items: list[str]) -> dict[str, tuple[Path, ...]]:
    from common import need_folder

    out = {}
    for item in items:
        name, sep, rest = item.partition("=")
        folders = rest.split(":")
        if not (sep and name and len(folders) >= 2 and all(folders)):
            raise SystemExit(f"{item!r}: expected NAME=TODAYS_MEMBERS_FOLDER:GUIDED_MEMBER_FOLDER[:MORE_GUIDED_FOLDERS]")
        out[name] = tuple(need_folder(f) for f in folders)
    return out


def compared(base: dict[str, bool], other: dict[str, bool]) -> dict[str, Any]:
    """Failures of both on the pairs they share, pairs ``other`` fixes / breaks, one-sided exact McNemar p."""
    ids = sorted(set(base) & set(other))
    a, b = [base[i] for i in ids], [other[i] for i in ids]
    fixed, broken, p = mcnemar_better(a, b)
    return {"n": len(ids), "failures_base": int(sum(a)), "failures": int(sum(b)), "fixed": fixed, "broken": broken, "p_better": p}


def _fused_row(name: str, cond: str, candidate: str, base: dict[str, bool], other: dict[str, bool]) -> dict[str, Any]:
    cmp = compared(base, other)
    return {
        "dataset": name,
        "condition": cond,
        "candidate": LABELS[candidate],
        "n": cmp["n"],
        "failures": cmp["failures"],
        "fail_pct": 100.0 * cmp["failures"] / cmp["n"],
        "failures_fuse": cmp["failures_base"],
        "fixed": cmp["fixed"],
        "broken": cmp["broken"],
        "p_better": cmp["p_better"],
    }


def _match_counts(rows: dict[str, Any]) -> float:
    return float(np.median([r["n_matches"] or 0 for r in rows.values()])) if rows else float("nan")


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine

    started = machine()
    sets = parse_sets(args.sets)
    candidates = CANDIDATES[args.variant]
    guided_key = STORED[args.variant][0]
    if args.beside:
        beside(args, sets, candidates, started)
        return
    flags = {n: {c: {k: fused_failures(f, c, k) for k in candidates} for c in CONDITIONS} for n, f in sets.items()}
    counts = {n: {k: {c: sum(flags[n][c][k].values()) for c in CONDITIONS} for k in candidates} for n in flags}
    fused_rows = [_fused_row(n, c, k, flags[n][c]["fuse"], flags[n][c][k]) for n in flags for c in CONDITIONS for k in candidates]
    alone_rows = []
    for n, f in sets.items():
        for c in CONDITIONS:
            rows = rows_of(f, c)
            base = failed(rows[XFEAT])
            for k in (XFEAT, GUIDED, guided_key) if guided_key != GUIDED else (XFEAT, GUIDED):
                cmp = compared(base, failed(rows[k]))
                alone_rows.append(
                    {
                        "dataset": n,
                        "condition": c,
                        "member": "grief-xfeat:scale=0.5,reference_width=1024" if k == XFEAT else k,
                        "n": cmp["n"],
                        "failures": cmp["failures"],
                        "fail_pct": 100.0 * cmp["failures"] / cmp["n"],
                        "fixed vs grief-xfeat": cmp["fixed"],
                        "broken vs grief-xfeat": cmp["broken"],
                        "p_better vs grief-xfeat": cmp["p_better"],
                        "matches per pair (median)": _match_counts(rows[k]),
                        # the XFeat votes' rows are the LighterGlue screen's run (or stored again: ``run``), each guided
                        # member's its own: compare times within a run only
                        "ms per pair (median)": median_ms(rows[k]),
                        "fuse failures it gets right": sum(
                            v and not failed(rows[k])[p] for p, v in flags[n][c]["fuse"].items() if p in rows[k]
                        ),
                        "run": _run_label(k, guided_key, sources(f, c)[k], f),
                    }
                )
    verdict = {k: keeps(counts, k) for k in candidates if k != "fuse"}
    for row in fused_rows + alone_rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    print(f"keep rule (changes the default): {verdict}")
    name = "guided" if args.variant == "plain" else f"guided-{args.variant}"
    finish(name, {"rows": fused_rows, "changes_default": verdict}, args.json, started)
    if args.json:
        finish(f"{name}-alone", {"rows": alone_rows}, str(args.json).replace(".json", "-alone.json"), started)


def beside(args: argparse.Namespace, sets: dict[str, tuple[Path, ...]], candidates: tuple[str, ...], started: Any) -> None:
    """Not part of the keep rule: each candidate's and each member's failures in the other conditions."""
    from common import finish

    guided_key = STORED[args.variant][0]
    rows_out = []
    for n, f in sets.items():
        for c in args.beside:
            flags = {k: fused_failures(f, c, k) for k in candidates}
            rows_out += [_fused_row(n, c, k, flags["fuse"], flags[k]) for k in candidates]
            rows = rows_of(f, c)
            for k in (XFEAT, guided_key):
                cmp = compared(failed(rows[XFEAT]), failed(rows[k]))
                rows_out.append(
                    {
                        "dataset": n,
                        "condition": c,
                        "candidate": f"{'grief-xfeat:scale=0.5,reference_width=1024' if k == XFEAT else k} alone",
                        "n": cmp["n"],
                        "failures": cmp["failures"],
                        "fail_pct": 100.0 * cmp["failures"] / cmp["n"],
                        "failures_fuse": sum(flags["fuse"][p] for p in rows[k] if p in flags["fuse"]),
                        "fixed": None,
                        "broken": None,
                        "p_better": None,
                    }
                )
    for row in rows_out:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    finish(f"guided-{args.variant}-beside", {"rows": rows_out, "part_of_the_rule": False}, args.json, started)


# --- check -------------------------------------------------------------------------------------


def check(args: argparse.Namespace) -> None:
    """The offline fusion against a real ``tralign evaluate`` run of the :data:`REAL` specs, pair by pair,
    per condition (a pair of the run in neither condition's stored members is counted missing)."""
    folders = parse_sets([f"set={args.members}"])["set"]
    check_against_run(
        args.run,
        REAL,
        lambda key, cond: fused(folders, cond, key),
        list(args.conditions),
        LABELS.__getitem__,
        "guided-check",
        args.json,
    )


def main() -> None:
    from night_members import members_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="step", required=True)
    m = members_step(sub)
    m.add_argument("--variant", choices=sorted(STORED), default="plain")
    m.add_argument("--conditions", nargs="+", default=list(CONDITIONS), help="clean or NAME-SEVERITY, e.g. fog-0.9")
    m.add_argument("--today", action="store_true", help="store today's members too (conditions the LighterGlue screen lacks)")
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs=2, help="NAME=TODAYS_MEMBERS_FOLDER:GUIDED_MEMBER_FOLDER[:MORE] for each data set")
    s.add_argument("--variant", choices=sorted(STORED), default="plain")
    s.add_argument("--beside", nargs="+", help="instead: the candidates' failures in these conditions (not the rule)")
    s.add_argument("--json")
    c = sub.add_parser("check")
    c.add_argument("run", help="a `tralign evaluate` run folder of REAL's specs")
    c.add_argument("members", help="TODAYS_MEMBERS_FOLDER:GUIDED_MEMBER_FOLDER of the same set")
    c.add_argument("--conditions", nargs="+", default=list(CONDITIONS), help="the members folder's conditions to check")
    c.add_argument("--json")
    p = sub.add_parser("specs", help="print a candidate's spec as `check` expects it in the run")
    p.add_argument("candidate", choices=sorted(REAL))
    args = parser.parse_args()
    if args.step == "specs":
        print(REAL[args.candidate])
        return
    {"members": members, "screen": screen, "check": check}[args.step](args)


if __name__ == "__main__":
    main()
