"""LighterGlue inside ``fuse`` at night, chosen leave-one-data-set-out (issue 21).

``grief-xfeat-lighterglue`` (XFeat + the LighterGlue matcher, GRIEF gate and vote) fails less often
than ``grief-xfeat`` alone at night 0.9 (docs/learned-features.md) but was never tried inside
``fuse``. The rule, fixed by the lead before any fused result (docs/night.md, "LighterGlue inside
`fuse`"), verbatim:

    Candidates (nothing tuned; two structural variants):
    * R ("replace"): `fuse` with `grief-xfeat:scale=0.5` replaced by `grief-xfeat-lighterglue` (full
      resolution, its defaults, as in learned-lg-night-*.json), the other members and options as
      today's default (same weights, same mimic for the Siamese member; if mimic cannot apply to the
      LighterGlue member, give it 0 and say so).
    * A ("add"): today's `fuse` plus `grief-xfeat-lighterglue` as a fourth member with the same fixed weight.
    On a tuning set T: drop candidates whose clean failures exceed today's fuse's on T; the fewest
    night-0.9 failures wins (tie: R, three members being cheaper); it must fail strictly fewer than
    `fuse` at night on T, else T picks nothing. Tune on Michigan (all-pairs), report on Stromovka, and
    the reverse: clean and night-0.9 fail %, pairs fixed / broken, one-sided exact McNemar ("fails less
    often"). A pick becomes a default candidate only if both directions pick the same variant, neither
    fails more often by day on the set it is reported on, and at night one has p < 0.05 and the other
    is not worse. A default change would then still need the full robustness grid (issue 21 section
    1) and a latency benchmark, which are NOT part of this screen: report only whether it qualifies.

How the candidates are run (:data:`REAL`): mimic applies to any member, so the LighterGlue member
gets the flag of the XFeat member it replaces (R: ``0|1|1``) or of the XFeat members (A: ``0|1|1|1``).
In R, ``share_xfeat=false``: with LighterGlue as the first XFeat member, ``fuse`` would otherwise
hand the Siamese member that member's full-resolution XFeat features (a 1024x384 input instead of
its own 512x192), a third change; without sharing it runs its own pass, as ``snn-xfeat`` alone
(within ~1e-3 px of today's shared features, docs/speed.md).

    python benchmarks/lighterglue_fuse.py members ../shared/data/stromovka --out /work/runs/lgfuse/strom
    python benchmarks/lighterglue_fuse.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/lgfuse/mich
    python benchmarks/lighterglue_fuse.py screen michigan=/work/runs/lgfuse/mich stromovka=/work/runs/lgfuse/strom \
        --json docs/results/lighterglue-fuse.json   # and -screen.json, -cost.json beside it
    # the offline fusion against a real `tralign evaluate` of REAL's specs on 20 Stromovka pairs, clean and night 0.9
    tralign evaluate ../shared/data/stromovka --limit 20 --condition clean --condition night --severity 0.9 -m fuse \
        -m 'fuse:members=grief-star-brief|grief-xfeat-lighterglue|snn-xfeat,mimic=0|1|1,share_xfeat=false' \
        -m 'fuse:members=grief-star-brief|grief-xfeat:scale=0.5;runtime=onnx|snn-xfeat|grief-xfeat-lighterglue,mimic=0|1|1|1' \
        -o /work/runs/lgfuse/check-strom --threads 1 -q
    python benchmarks/lighterglue_fuse.py check /work/runs/lgfuse/check-strom /work/runs/lgfuse/strom/clean \
        /work/runs/lgfuse/strom/night-0.9 --json docs/results/lighterglue-fuse-check.json

``members`` computes, per condition (clean, night 0.9 with condition seed 0), the members as
``fuse`` runs them, interleaved pair by pair so their costs come from the same run:
``grief-star-brief`` alone, the XFeat pair (``grief-xfeat:scale=0.5`` through onnxruntime and
``snn-xfeat`` from its features, ``mimic=1|1``) and ``grief-xfeat-lighterglue`` (``mimic=1``), each
estimate stored (``night_members.compact``); the folder is checkpointed every 10 pairs and resumes.
``screen`` fuses the stored estimates with ``night_fusion.MemoFusion`` (``FusedAligner.fuse``).
Failure: ``|error| > 35 px`` or no estimate.
"""

from __future__ import annotations

import argparse
import os
import pickle
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import is_failure

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
LG = "grief-xfeat-lighterglue"
#: the stored members: key -> how ``members`` runs it (a fusion, so mimic works as inside ``fuse``)
STAR, XFEAT, SNN = "grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat"
PAIR_SPEC = "fuse:xfeat_runtime=onnx,members=grief-xfeat:scale=0.5|snn-xfeat,mimic=1|1"
LG_SPEC = f"fuse:members={LG},mimic=1"
#: candidate -> its members (keys of the stored rows), in fusion order
MEMBERS = {"fuse": (STAR, XFEAT, SNN), "R": (STAR, LG, SNN), "A": (STAR, XFEAT, SNN, LG)}
#: candidate -> the spec a real ``tralign evaluate`` runs (``check``)
REAL = {
    "fuse": "fuse",
    "R": f"fuse:members=grief-star-brief|{LG}|snn-xfeat,mimic=0|1|1,share_xfeat=false",
    "A": f"fuse:members=grief-star-brief|grief-xfeat:scale=0.5;runtime=onnx|snn-xfeat|{LG},mimic=0|1|1|1",
}
LABELS = {
    "fuse": "today's fuse",
    "R": "R: grief-xfeat:scale=0.5 replaced by grief-xfeat-lighterglue",
    "A": "A: fuse + grief-xfeat-lighterglue",
}


def _fused_spec(candidate: str) -> str:
    """The members of ``candidate`` as ``MemoFusion`` takes them (weights 1, the first member's bins: STAR/BRIEF's)."""
    return "|".join("grief-xfeat:scale=0.5;runtime=onnx" if m == XFEAT else m for m in MEMBERS[candidate])


# --- members -----------------------------------------------------------------------------------


class _Timed:
    """One aligner's preparations (each image once, its time kept) and compares of a condition's pairs."""

    def __init__(self, spec: str, images: Any):
        from tralign.methods import make_method

        self.aligner = make_method(spec)
        self.images = images
        self.prepared: dict[str, tuple[Any, float]] = {}

    def prep(self, ref: Any) -> tuple[Any, float]:
        if ref.key not in self.prepared:
            img = self.images.get(ref, self.aligner.color)
            start = time.perf_counter()
            value = self.aligner.prepare(img)
            self.prepared[ref.key] = (value, (time.perf_counter() - start) * 1000)
        return self.prepared[ref.key]

    def run(self, pair: Any) -> tuple[list[Any], dict[str, float]]:
        """The estimates of ``pair`` (one per member; a plain aligner: one) and its times: both
        preparations and the compare (``ms``), the live image's preparation and the compare (``live_ms``)."""
        (a, map_ms), (b, live_ms) = self.prep(pair.map_image), self.prep(pair.live_image)
        start = time.perf_counter()
        if hasattr(self.aligner, "member_estimates"):
            estimates = self.aligner.member_estimates(a, b)
        else:
            estimates = [self.aligner.compare(a, b)]
        compare_ms = (time.perf_counter() - start) * 1000
        return estimates, {"ms": map_ms + live_ms + compare_ms, "live_ms": live_ms + compare_ms, "compare_ms": compare_ms}


def _save(path: Path, stored: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(stored))
    tmp.replace(path)


def member_keys(runner: str) -> tuple[str, ...]:
    """The stored members a runner's estimates are: the XFeat pair is two (its votes and the Siamese curve)."""
    return (XFEAT, SNN) if runner == "pair" else (runner,)


def store_rows(
    path: Path,
    stored: dict[str, Any],
    todo: list[Any],
    runners: dict[str, Any],
    cond: str,
    after: Callable[[Any], None] | None = None,
) -> None:
    """Run every runner on every pair of ``todo``, interleaved (a load spike hits every member), into
    ``stored["rows"][member][pair id]`` (:func:`night_members.compact` plus the gt and the runner's times, shared by
    the XFeat pair's two members); ``after(pair)`` records more per pair; saved every 10 pairs, so a re-run resumes."""
    from night_members import compact

    rows = stored["rows"]
    started = time.time()
    for i, pair in enumerate(todo, 1):
        for name, runner in runners.items():
            estimates, times = runner.run(pair)
            for key, est in zip(member_keys(name), estimates, strict=True):
                row = compact(est)
                row.update(gt=pair.gt_shift, **times)
                rows[key][pair.id] = row
        if after is not None:
            after(pair)
        if i % 10 == 0 or i == len(todo):
            _save(path, stored)
            print(f"{cond:>15} {i}/{len(todo)} pairs, {time.time() - started:.0f} s", flush=True)


_LOADED: dict[Path, dict[str, Any]] = {}


def load_stored(path: Path, script: str) -> dict[str, Any]:
    """A ``members.pkl`` (read once per process), or a stop naming the ``members`` commands of ``script``'s docstring."""
    if path not in _LOADED:
        if not path.exists():
            raise SystemExit(f"missing {path}: make it with the `members` commands in the docstring of benchmarks/{script}")
        _LOADED[path] = pickle.loads(path.read_bytes())
    return _LOADED[path]


def members(args: argparse.Namespace) -> None:
    from night_members import Images, condition_pairs

    from tralign.evaluation.executors import set_up_evaluation_process
    from tralign.images import to_gray
    from tralign.methods.mimic import glared

    set_up_evaluation_process(1)
    for cond, pairs, folder in condition_pairs(args, CONDITIONS):
        path = folder / "members.pkl"
        stored: dict[str, Any] = pickle.loads(path.read_bytes()) if path.exists() else {}
        rows: dict[str, dict[str, Any]] = stored.setdefault("rows", {k: {} for k in (STAR, XFEAT, SNN, LG)})
        stored.setdefault("glared_live", {})
        todo = [p for p in pairs if not all(p.id in rows[k] for k in rows)]
        images = Images()
        runners = {STAR: _Timed(STAR, images), "pair": _Timed(PAIR_SPEC, images), LG: _Timed(LG_SPEC, images)}

        def record_glare(pair: Any, images: Any = images, glared_live: dict[str, bool] = stored["glared_live"]) -> None:
            # mimic re-tones the map only for a glared live image: how often its gate opened here
            glared_live[pair.id] = bool(glared(to_gray(images.get(pair.live_image, False))))

        store_rows(path, stored, todo, runners, cond, after=record_glare)
        for key in rows:
            print(
                f"{cond:>10} {key:28s} fail {fail_pct(rows[key]):5.1f} %  median {median_ms(rows[key]):7.0f} ms/pair", flush=True
            )


def failed(rows: dict[str, Any]) -> dict[str, bool]:
    """pair id -> no estimate or |error| > THRESHOLD, of a member's stored rows."""
    return {pid: is_failure(r["shift"], r["gt"], THRESHOLD) for pid, r in rows.items()}


def fail_pct(rows: dict[str, Any]) -> float:
    return 100.0 * float(np.mean(list(failed(rows).values()))) if rows else float("nan")


def median_ms(rows: dict[str, Any], key: str = "ms") -> float:
    return float(np.median([r[key] for r in rows.values()])) if rows else float("nan")


# --- screen ------------------------------------------------------------------------------------

_FUSIONS: dict[str, Any] = {}


def load(folder: Path) -> dict[str, Any]:
    return load_stored(folder / "members.pkl", "lighterglue_fuse.py")


def fused(folder: Path, candidate: str) -> dict[str, tuple[float | None, float]]:
    """pair id -> (fused shift, gt) of ``candidate`` from the stored members of one condition."""
    from night_fusion import MemoFusion, fuse_all

    rows = load(folder)["rows"]
    common = set.intersection(*(set(rows[k]) for k in MEMBERS[candidate]))
    stored = [{pid: rows[k][pid] for pid in sorted(common)} for k in MEMBERS[candidate]]
    if candidate not in _FUSIONS:
        _FUSIONS[candidate] = MemoFusion(members=_fused_spec(candidate))
    return {pid: (s, g) for pid, (s, g, _) in fuse_all(_FUSIONS[candidate], stored).items()}


def fused_failures(folder: Path, candidate: str) -> dict[str, bool]:
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g) in fused(folder, candidate).items()}


def pick(counts: dict[str, dict[str, int]]) -> str | None:
    """The rule (fixed before any fused result, module docstring): None when the set picks nothing."""
    today = counts["fuse"]
    eligible = [c for c in ("R", "A") if counts[c]["clean"] <= today["clean"]]
    best = min(eligible, key=lambda c: (counts[c]["night-0.9"], c != "R"), default=None)
    return best if best is not None and counts[best]["night-0.9"] < today["night-0.9"] else None


def mcnemar_better(base: list[bool], other: list[bool]) -> tuple[int, int, float]:
    """Pairs ``other`` fixes and breaks against ``base`` and the one-sided exact McNemar p of
    H1: ``other`` fails less often."""
    from scipy.stats import binomtest

    a, b = np.array(base), np.array(other)
    fixed, broken = int(np.sum(a & ~b)), int(np.sum(~a & b))
    p = binomtest(fixed, fixed + broken, 0.5, alternative="greater").pvalue if fixed + broken else 1.0
    return fixed, broken, float(p)


def pick_reports(flags: dict[str, dict[str, dict[str, dict[str, bool]]]], choose: Any) -> list[dict[str, Any]]:
    """Each set's pick (``choose(tuning set)``, None: nothing) reported on the other sets, per condition:
    failures of ``fuse`` and of the pick on the same pairs, pairs fixed / broken, one-sided McNemar."""
    lodo_rows = []
    for tune in flags:
        chosen = choose(tune)
        for report in (r for r in flags if r != tune):
            for c in CONDITIONS:
                today = flags[report][c]["fuse"]
                other = today if chosen is None else flags[report][c][chosen]
                ids = sorted(today)
                base, new = [today[i] for i in ids], [other[i] for i in ids]
                fixed, broken, p = mcnemar_better(base, new)
                lodo_rows.append(
                    {
                        "tuned_on": tune,
                        "reported_on": report,
                        "condition": c,
                        "pick": "none" if chosen is None else chosen,
                        "n": len(ids),
                        "failures_fuse": int(sum(base)),
                        "failures_pick": int(sum(new)),
                        "fail_pct_fuse": 100.0 * float(np.mean(base)),
                        "fail_pct_pick": 100.0 * float(np.mean(new)),
                        "fixed": fixed,
                        "broken": broken,
                        "p_better": p,
                    }
                )
    return lodo_rows


def qualifies(lodo_rows: list[dict[str, Any]]) -> tuple[bool, str]:
    """Whether the picks make a default candidate (the rule's last sentence), and why (not)."""
    picks = {r["tuned_on"]: r["pick"] for r in lodo_rows}
    if "none" in picks.values():
        return False, "a set picks nothing: " + ", ".join(f"{t} picks {p}" for t, p in picks.items())
    if len(set(picks.values())) != 1:
        return False, "the two sets pick different variants: " + ", ".join(f"{t} picks {p}" for t, p in picks.items())
    by = {(r["reported_on"], r["condition"]): r for r in lodo_rows}
    day_worse = [s for (s, c), r in by.items() if c == "clean" and r["failures_pick"] > r["failures_fuse"]]
    if day_worse:
        return False, "fails more often by day on " + ", ".join(day_worse)
    night = [r for (s, c), r in by.items() if c == "night-0.9"]
    if not any(r["p_better"] < 0.05 for r in night):
        return False, "at night no direction has p < 0.05"
    if any(r["failures_pick"] > r["failures_fuse"] for r in night):
        return False, "at night one direction fails more often"
    return True, "both directions pick the same variant, none worse by day, at night p < 0.05 on one and not worse on the other"


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine, named_folders

    started = machine()
    roots = named_folders(args.sets)
    flags = {n: {c: {k: fused_failures(Path(r) / c, k) for k in MEMBERS} for c in CONDITIONS} for n, r in roots.items()}
    counts = {n: {k: {c: sum(flags[n][c][k].values()) for c in CONDITIONS} for k in MEMBERS} for n in flags}
    screen_rows = [
        {
            "dataset": n,
            "candidate": LABELS[k],
            "members": len(MEMBERS[k]),
            **{f"{c}_fail_pct": 100.0 * counts[n][k][c] / len(flags[n][c][k]) for c in CONDITIONS},
            **{f"{c}_failures": counts[n][k][c] for c in CONDITIONS},
            "n": len(flags[n]["clean"][k]),
        }
        for n in flags
        for k in MEMBERS
    ]
    lodo_rows = pick_reports(flags, lambda tune: pick(counts[tune]))
    ok, why = qualifies(lodo_rows)
    cost_rows = []
    for n, root in roots.items():
        for c in CONDITIONS:
            stored = load(Path(root) / c)
            for key, label in ((STAR, STAR), (XFEAT, "grief-xfeat:scale=0.5 (its XFeat pass feeds snn-xfeat too)"), (LG, LG)):
                rows = stored["rows"][key]
                cost_rows.append(
                    {
                        "dataset": n,
                        "condition": c,
                        "member": label,
                        "pairs": len(rows),
                        "member fail %": fail_pct(rows),
                        "ms per pair (median)": median_ms(rows),
                        "live image + compare ms (median)": median_ms(rows, "live_ms"),
                        "compare ms (median)": median_ms(rows, "compare_ms"),
                        "glared live images (mimic gate open)": int(sum(stored["glared_live"].values())),
                    }
                )
            cost_rows.append(
                {
                    "dataset": n,
                    "condition": c,
                    "member": SNN,
                    "pairs": len(stored["rows"][SNN]),
                    "member fail %": fail_pct(stored["rows"][SNN]),
                }
            )
    for row in screen_rows + lodo_rows + cost_rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    print(f"default candidate: {ok} ({why})")
    finish("lighterglue-fuse", {"rows": lodo_rows, "default_candidate": ok, "why": why}, args.json, started)
    if args.json:
        finish("lighterglue-fuse-screen", {"rows": screen_rows}, str(args.json).replace(".json", "-screen.json"), started)
        finish("lighterglue-fuse-cost", {"rows": cost_rows}, str(args.json).replace(".json", "-cost.json"), started)


# --- check -------------------------------------------------------------------------------------


def against_real(rows: Any, offline: dict[str, dict[str, tuple[float | None, float]]]) -> tuple[dict[str, dict[str, Any]], int]:
    """A real run's estimates of one method (``rows``: its ``pair_id``, ``estimate``, ``gt``) against the
    offline fusion, per condition of ``offline`` (condition -> pair id -> (shift, gt)): pairs, those where
    an estimate was found by one side only, those whose failure differs, those identical and the largest
    |difference| in px; and the run's pairs in no condition's stored members."""
    tally: dict[str, dict[str, Any]] = {c: {"pairs": 0, "found_differs": 0, "failure_differs": 0, "diffs": []} for c in offline}
    missing = 0
    for pid, est, gt in zip(rows["pair_id"], rows["estimate"], rows["gt"], strict=True):
        cond = next((c for c, shifts in offline.items() if pid in shifts), None)
        if cond is None:
            missing += 1
            continue
        shift, t = offline[cond][pid][0], tally[cond]
        real = None if est is None or not np.isfinite(est) else float(est)
        t["pairs"] += 1
        if (shift is None) != (real is None):
            t["found_differs"] += 1
        elif shift is not None and real is not None:
            t["diffs"].append(abs(shift - real))
        t["failure_differs"] += is_failure(shift, gt, THRESHOLD) != is_failure(real, gt, THRESHOLD)
    for t in tally.values():
        diffs = t.pop("diffs")
        t.update(identical=int(sum(d == 0 for d in diffs)), max_abs_diff_px=float(max(diffs)) if diffs else 0.0)
    return tally, missing


def check_against_run(
    run: Path,
    real: dict[str, str],
    offline_of: Callable[[str, str], Any],
    conditions: list[str],
    label_of: Callable[[str], str],
    benchmark: str,
    json_path: str | None,
    with_method: bool = False,
) -> list[dict[str, Any]]:
    """A screen's offline fusion against a real ``tralign evaluate`` run of its ``real`` specs (key -> spec), pair
    by pair, per condition: ``offline_of(key, condition)`` is the stored fusion; a pair of the run in none of the
    conditions' stored members is counted missing. Written to ``json_path`` as ``benchmark``."""
    import json

    from common import need_folder

    from tralign.evaluation.store import load_results

    frame = load_results(need_folder(run))
    key_of = {spec: k for k, spec in real.items()}
    report = []
    for method, rows in frame.groupby("method"):
        key = key_of.get(str(method))
        if key is None:
            continue
        tally, missing = against_real(rows, {c: offline_of(key, c) for c in conditions})
        for cond, t in tally.items():
            row = {"candidate": label_of(key), **({"method": str(method)} if with_method else {}), "condition": cond, **t}
            row["not_in_members"] = missing
            report.append(row)
            print(row, flush=True)
    if json_path:
        result = {"benchmark": benchmark, "run": str(run), "rows": report}
        Path(json_path).write_text(json.dumps(result, indent=2) + "\n")
    return report


def check(args: argparse.Namespace) -> None:
    """The offline fusion against a real ``tralign evaluate`` run of the :data:`REAL` specs, pair by pair,
    per condition (each members folder: one condition; a pair of the run in none of them is counted missing)."""
    folder_of = {folder.name: folder for folder in args.members}
    check_against_run(
        args.run,
        REAL,
        lambda key, cond: fused(folder_of[cond], key),
        list(folder_of),
        LABELS.__getitem__,
        "lighterglue-fuse-check",
        args.json,
        with_method=True,
    )


def main() -> None:
    from night_members import members_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="step", required=True)
    members_step(sub)
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs=2, help="NAME=MEMBER_FOLDER for each data set")
    s.add_argument("--json")
    c = sub.add_parser("check")
    c.add_argument("run", help="a `tralign evaluate` run folder of REAL's specs")
    c.add_argument("members", type=Path, nargs="+", help="the members folders (one per condition) of the same set")
    c.add_argument("--json")
    args = parser.parse_args()
    {"members": members, "screen": screen, "check": check}[args.step](args)


if __name__ == "__main__":
    main()
