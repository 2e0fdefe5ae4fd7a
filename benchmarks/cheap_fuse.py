"""Is there a cheaper `fuse` configuration that loses nothing? A leave-one-data-set-out screen (issue 23).

The candidates (:data:`CANDIDATES`, fixed before any accuracy was looked at) change only how
many features two members keep and the size of XFeat's input; ``snn-xfeat`` is unchanged (it
reads the shared XFeat pass, so at scale 0.4 it sees a smaller input). The rule
(:func:`pick`, also fixed before) is in docs/robot.md, "A cheaper default `fuse`?".

    # 1. cost: every candidate's latency per 768x480 frame, interleaved with star-brief, one thread
    python benchmarks/cheap_fuse.py latency --frames 120 --json docs/results/cheap-fuse-latency.json
    # 2. accuracy of every member variant, once per set and condition (clean, night 0.9), stored
    python benchmarks/cheap_fuse.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/cheapfuse/mem-mich
    python benchmarks/cheap_fuse.py members ../shared/data/stromovka --out /work/runs/cheapfuse/mem-strom
    # 3. fuse offline, apply the rule in both directions, write the tables' JSON
    python benchmarks/cheap_fuse.py screen michigan=/work/runs/cheapfuse/mem-mich stromovka=/work/runs/cheapfuse/mem-strom \
        --latency docs/results/cheap-fuse-latency.json --out docs/results/cheap-fuse
    # 4. the offline fusion against a real `tralign evaluate` of the same candidates (RUN), every pair
    python benchmarks/cheap_fuse.py check RUN /work/runs/cheapfuse/mem-strom --dataset stromovka --condition night-0.9 \
        --json docs/results/cheap-fuse-check.json

Members are evaluated as ``fuse`` runs them: ``grief-star-brief`` on its own (it takes no part in
the shared pass), the XFeat pair through a two-member ``fuse`` (one XFeat pass through onnxruntime,
``snn-xfeat`` from its features), each member compared on its own and its estimate stored
(``night_members.compact``); the fusion of the stored estimates is ``night_fusion.MemoFusion``.
Failure: ``|error| > 35 px`` or no estimate.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
STAR_FEATURES = (1600, 1200, 800)  # grief-star-brief's n_features (1600: today's)
XFEAT_VARIANTS = ((0.5, 1600), (0.5, 1000), (0.5, 800), (0.4, 1600))  # grief-xfeat's (scale, n_features); first: today's
MEMBER_XFEAT = (*XFEAT_VARIANTS, (0.4, 800))  # every grief-xfeat variant a candidate uses
TODAY = "fuse"


def star_member(n: int) -> str:
    return "grief-star-brief" if n == 1600 else f"grief-star-brief:n_features={n}"


def xfeat_member(scale: float, n: int) -> str:
    return f"grief-xfeat:scale={scale:g}" + ("" if n == 1600 else f";n_features={n}")


def candidate_spec(n_star: int, scale: float, n_xfeat: int) -> str:
    """The fuse spec of one candidate; today's configuration is plain ``fuse``."""
    if (n_star, scale, n_xfeat) == (1600, 0.5, 1600):
        return TODAY
    return f"fuse:xfeat_runtime=onnx,members={star_member(n_star)}|{xfeat_member(scale, n_xfeat)}|snn-xfeat"


#: (spec, grief-star-brief n_features, grief-xfeat scale, grief-xfeat n_features); fixed before measuring accuracy:
#: the 12 combinations, and one cheaper still (a 3-frame latency smoke test had the 12 all above 3x star-brief)
CANDIDATES = [(candidate_spec(s, sc, x), s, sc, x) for s in STAR_FEATURES for sc, x in XFEAT_VARIANTS]
CANDIDATES.append((candidate_spec(800, 0.4, 800), 800, 0.4, 800))


def config_label(n_star: int, scale: float, n_xfeat: int) -> str:
    """A candidate's name in the tables (a spec's '|' would split a Markdown cell)."""
    today = " (today's fuse)" if (n_star, scale, n_xfeat) == (1600, 0.5, 1600) else ""
    return f"STAR/BRIEF {n_star}, XFeat scale {scale:g} / {n_xfeat}{today}"


LABELS = {c[0]: config_label(*c[1:]) for c in CANDIDATES}


def xfeat_key(scale: float, n: int) -> str:
    return f"xfeat-s{scale:g}-n{n}"


def snn_key(scale: float) -> str:
    return f"snn-xfeat-s{scale:g}"  # its features come from the shared pass: they depend on the scale only


# --- 1. latency ------------------------------------------------------------------------------------


def latency(args: argparse.Namespace) -> None:
    from common import machine
    from robot_latency import add_ratios, pin_threads, rows_of, run, uptime

    pin_threads(1)
    names = ["star-brief"] + ([c[0] for c in CANDIDATES] if not args.only else [CANDIDATES[i][0] for i in args.only])
    before, load = uptime(), list(os.getloadavg())
    results = run(names, args.frames)
    after = uptime()
    for r in results.values():
        add_ratios(r, results["star-brief"])
    rows = rows_of(results)
    label = {c[0]: (c[1], c[2], c[3]) for c in CANDIDATES}
    for row in rows:
        n_star, scale, n_xfeat = label.get(row["method"], (None, None, None))
        row.update(
            star_n_features=n_star, xfeat_scale=scale, xfeat_n_features=n_xfeat, config=LABELS.get(row["method"], row["method"])
        )
        print(f"{row['method']:100s} {row['median_ms']:7.1f} ms  x{row['ratio_to_reference']:.2f}", flush=True)
    described = machine()
    described.update(load_average=load, load_average_after=list(os.getloadavg()), uptime_before=before, uptime_after=after)
    only = f" --only {' '.join(map(str, args.only))}" if args.only else ""
    meta = {"command": f"python benchmarks/cheap_fuse.py latency --frames {args.frames}{only}", "size": "768x480", "threads": 1}
    Path(args.json).write_text(
        json.dumps(
            {"benchmark": "cheap-fuse-latency", "meta": meta, "results": results, "rows": rows, "machine": described}, indent=2
        )
    )
    print(f"uptime before: {before}\nuptime after:  {after}")


# --- 2. members ------------------------------------------------------------------------------------


def _store(path: Path, rows: dict[str, Any], seconds: float) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps({"rows": rows, "seconds": seconds}))
    tmp.replace(path)


def xfeat_pair_rows(
    scale: float, n: int, pairs: list[Any], images: Any, mimic: bool = False
) -> tuple[dict[str, Any], dict[str, Any]]:
    """grief-xfeat's and snn-xfeat's stored estimates, prepared as in ``fuse`` (one shared XFeat pass); ``mimic``: both
    compared with the map re-toned for a glared live image, as the default ``fuse`` does (``fuse:mimic=0|1|1``)."""
    from night_members import compact

    from tralign.methods import make_method

    flags = ",mimic=1|1" if mimic else ""
    pair = make_method(f"fuse:xfeat_runtime=onnx,members={xfeat_member(scale, n)}|snn-xfeat{flags}")
    assert pair.shared_xfeat is not None
    prepared: dict[str, Any] = {}

    def prep(ref: Any) -> Any:
        if ref.key not in prepared:
            prepared[ref.key] = pair.prepare(images.get(ref, pair.color))
        return prepared[ref.key]

    out: tuple[dict[str, Any], dict[str, Any]] = ({}, {})
    for p in pairs:
        estimates = pair.member_estimates(prep(p.map_image), prep(p.live_image))
        for i, rows in enumerate(out):
            row = compact(estimates[i])
            row["gt"] = p.gt_shift
            rows[p.id] = row
    return out


def members(args: argparse.Namespace) -> None:
    from night_members import Images, condition_pairs, run_one

    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    for cond, pairs, folder in condition_pairs(args, CONDITIONS):
        images = Images()
        for n in STAR_FEATURES:
            path = folder / f"star-n{n}.pkl"
            if not path.exists():
                start = time.time()
                _store(path, run_one(star_member(n), pairs, None, images)["rows"], time.time() - start)
            print(f"{cond:>10} {path.name:24s} fail {fail_pct(load(path)):5.1f} %", flush=True)
        for scale, n in MEMBER_XFEAT:
            path, snn_path = folder / f"{xfeat_key(scale, n)}.pkl", folder / f"{snn_key(scale)}.pkl"
            if not path.exists():
                start = time.time()
                xfeat_rows, snn_rows = xfeat_pair_rows(scale, n, pairs, images)
                if not snn_path.exists():  # the same for every n_features at this scale (dense features)
                    _store(snn_path, snn_rows, time.time() - start)
                _store(path, xfeat_rows, time.time() - start)
            print(f"{cond:>10} {path.name:24s} fail {fail_pct(load(path)):5.1f} %", flush=True)


_LOADED: dict[Path, dict[str, Any]] = {}


def load(path: Path) -> dict[str, Any]:
    if path not in _LOADED:
        _LOADED[path] = pickle.loads(path.read_bytes())["rows"]
    return _LOADED[path]


def failed(rows: dict[str, Any]) -> dict[str, bool]:
    """pair id -> no estimate or |error| > THRESHOLD, of a member's stored rows."""
    from common import is_failure

    return {pid: is_failure(r["shift"], r["gt"], THRESHOLD) for pid, r in rows.items()}


def fail_pct(rows: dict[str, Any]) -> float:
    return 100.0 * float(np.mean(list(failed(rows).values())))


# --- 3. offline fusion, the rule, the tables --------------------------------------------------------


_FUSIONS: dict[str, Any] = {}


def fused_failures(folder: Path, n_star: int, scale: float, n_xfeat: int) -> dict[str, Any]:
    """pair id -> (failed, fused shift) for one candidate from the stored members of one condition."""
    from common import is_failure
    from night_fusion import MemoFusion, fuse_all

    stored = [load(folder / f"star-n{n_star}.pkl"), load(folder / f"{xfeat_key(scale, n_xfeat)}.pkl")]
    stored.append(load(folder / f"{snn_key(scale)}.pkl"))
    specs = f"{star_member(n_star)}|{xfeat_member(scale, n_xfeat)};runtime=onnx|snn-xfeat"
    if specs not in _FUSIONS:
        _FUSIONS[specs] = MemoFusion(members=specs)
    fused = fuse_all(_FUSIONS[specs], stored)
    return {pid: (is_failure(s, g, THRESHOLD), s) for pid, (s, g, _) in fused.items()}


def pick(screen: dict[str, dict[str, int]], ratios: dict[str, float]) -> str:
    """The rule (fixed before any fused accuracy was seen): among the candidates whose failures on the
    tuning set are <= today's fuse's in both conditions, the one with the smallest latency ratio to
    star-brief (ties: fewer failures summed over both conditions, then the order of CANDIDATES)."""
    today = screen[TODAY]
    eligible = [c[0] for c in CANDIDATES if all(screen[c[0]][cond] <= today[cond] for cond in CONDITIONS)]
    return min(eligible, key=lambda spec: (ratios[spec], sum(screen[spec].values())))


def mcnemar_worse(base: list[bool], other: list[bool]) -> tuple[int, int, float]:
    """Pairs fixed and broken by ``other`` against ``base`` and the one-sided exact McNemar p of
    H1: ``other`` fails more often (the risk of a cheaper configuration)."""
    from scipy.stats import binomtest

    a, b = np.array(base), np.array(other)
    fixed, broken = int(np.sum(a & ~b)), int(np.sum(~a & b))
    p = binomtest(broken, fixed + broken, 0.5, alternative="greater").pvalue if fixed + broken else 1.0
    return fixed, broken, float(p)


def screen(args: argparse.Namespace) -> None:
    from common import machine, named_folders

    roots = named_folders(args.sets)
    timing = json.loads(Path(args.latency).read_text())
    latency_rows = {r["method"]: r for r in timing["rows"]}
    ratios = {c[0]: latency_rows[c[0]]["ratio_to_reference"] for c in CANDIDATES}
    flags: dict[str, dict[str, dict[str, dict[str, bool]]]] = {}  # set -> cond -> spec -> pair -> failed
    for name, root in roots.items():
        flags[name] = {}
        for cond in CONDITIONS:
            flags[name][cond] = {
                c[0]: {pid: f for pid, (f, _) in fused_failures(Path(root) / cond, *c[1:]).items()} for c in CANDIDATES
            }
    screen_rows, lodo_rows = [], []
    counts = {n: {c[0]: {cond: sum(flags[n][cond][c[0]].values()) for cond in CONDITIONS} for c in CANDIDATES} for n in flags}
    for spec, n_star, scale, n_xfeat in CANDIDATES:
        row: dict[str, Any] = {
            "candidate": spec,
            "config": LABELS[spec],
            "star_n": n_star,
            "xfeat_scale": scale,
            "xfeat_n": n_xfeat,
        }
        row["ratio_to_star_brief"] = ratios[spec]
        row["p95_ratio_to_star_brief_p95"] = latency_rows[spec]["p95_ratio_to_reference_p95"]
        for n in flags:
            for cond in CONDITIONS:
                pairs = flags[n][cond][spec]
                row[f"{n}_{cond}_fail_pct"] = 100.0 * counts[n][spec][cond] / len(pairs)
            row[f"{n}_no_worse"] = all(counts[n][spec][cond] <= counts[n][TODAY][cond] for cond in CONDITIONS)
        screen_rows.append(row)
    for tune in flags:
        chosen = pick(counts[tune], ratios)
        for report in (r for r in flags if r != tune):
            for cond in CONDITIONS:
                ids = sorted(flags[report][cond][TODAY])
                base = [flags[report][cond][TODAY][i] for i in ids]
                other = [flags[report][cond][chosen][i] for i in ids]
                fixed, broken, p = mcnemar_worse(base, other)
                lodo_rows.append(
                    {
                        "tuned_on": tune,
                        "reported_on": report,
                        "condition": cond,
                        "pick": chosen,
                        "pick_config": LABELS[chosen],
                        "ratio_to_star_brief": ratios[chosen],
                        "n": len(ids),
                        "fail_pct_fuse": 100.0 * np.mean(base),
                        "fail_pct_pick": 100.0 * np.mean(other),
                        "fixed": fixed,
                        "broken": broken,
                        "p_worse": p,
                    }
                )
    for suffix, rows in (("screen", screen_rows), ("lodo", lodo_rows)):
        path = Path(f"{args.out}-{suffix}.json")
        # the machine line is the latency run's (its load is what the ratios depend on); the fusion's is kept too
        result = {"benchmark": f"cheap-fuse-{suffix}", "rows": rows, "machine": timing["machine"], "screened_on": machine()}
        path.write_text(json.dumps(result, indent=2))
        for r in rows:
            print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}, flush=True)


def check(args: argparse.Namespace) -> None:
    """Offline fusion against a real ``tralign evaluate`` of the same candidates: every pair's shift."""
    from common import is_failure, no_estimate

    from tralign.evaluation.runner import load_results

    frame = load_results(args.run)
    night = frame["pair_id"].astype(str).str.contains("@night-s0.9", regex=False)
    frame = frame[night if args.condition == "night-0.9" else ~frame["pair_id"].astype(str).str.contains("@", regex=False)]
    by_spec = {c[0]: c for c in CANDIDATES}
    report = []
    for method, rows in frame.groupby("method"):
        if method not in by_spec:
            continue
        offline = fused_failures(Path(args.members) / args.condition, *by_spec[method][1:])
        diffs, missing, found_differs, real_fails = [], 0, 0, 0
        for pid, est, gt in zip(rows["pair_id"], rows["estimate"], rows["gt"], strict=True):
            if pid not in offline:
                missing += 1
                continue
            shift = offline[pid][1]
            real = None if no_estimate(est) else float(est)
            real_fails += is_failure(real, gt, THRESHOLD)
            if no_estimate(shift) != (real is None):
                found_differs += 1
            elif real is not None:
                diffs.append(abs(shift - real))
        row = {"dataset": args.dataset, "condition": args.condition, "config": LABELS[str(method)], "method": method}
        row.update(pairs=len(rows), missing=missing, found_differs=found_differs)
        row["fail_pct_evaluate"] = 100.0 * real_fails / len(rows)
        row["fail_pct_offline"] = 100.0 * float(np.mean([offline[pid][0] for pid in rows["pair_id"] if pid in offline]))
        row["max_abs_diff_px"] = float(max(diffs)) if diffs else 0.0
        report.append(row)
        print(row, flush=True)
    if args.json:  # one file for every set and condition: rows of other (dataset, condition) are kept
        path = Path(args.json)
        kept = json.loads(path.read_text())["rows"] if path.exists() else []
        kept = [r for r in kept if (r["dataset"], r["condition"]) != (args.dataset, args.condition)]
        path.write_text(json.dumps({"benchmark": "cheap-fuse-check", "rows": kept + report}, indent=2))


def main() -> None:
    from night_members import members_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("latency")
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--json", required=True)
    p.add_argument("--only", type=int, nargs="*", help="indices into CANDIDATES (default: all)")
    members_step(sub)
    p = sub.add_parser("screen")
    p.add_argument("sets", nargs=2, help="NAME=MEMBERS_ROOT for each data set")
    p.add_argument("--latency", required=True)
    p.add_argument("--out", required=True)
    p = sub.add_parser("check")
    p.add_argument("run", type=Path)
    p.add_argument("members", type=Path, help="the members root of the same data set")
    p.add_argument("--condition", default="clean", choices=CONDITIONS)
    p.add_argument("--dataset", required=True, help="its name in the JSON")
    p.add_argument("--json")
    args = parser.parse_args()
    {"latency": latency, "members": members, "screen": screen, "check": check}[args.command](args)


if __name__ == "__main__":
    main()
