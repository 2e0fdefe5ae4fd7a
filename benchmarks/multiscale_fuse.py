"""A fourth ``fuse`` member at a coarser XFeat scale, chosen leave-one-data-set-out (issue 21).

At night 0.9 a coarser XFeat input fails less often on Michigan and, at 0.4, on Stromovka
(docs/night.md, "A coarser XFeat scale at night"), but every coarser scale loses by day on
Stromovka, so a switch between scales failed. This screen adds the coarser member *beside*
today's three, with the same fixed weight, so the fusion can use its evidence where the others
have none. The candidates and the rule were written before any fused result was computed
(docs/night.md, "A fourth member at a coarser scale"):

* candidates: ``fuse`` + ``grief-xfeat:scale=s`` for s in 0.4, 0.35, 0.3, 0.25;
* on the tuning set, drop those whose clean failures exceed today's ``fuse``'s; the fewest night-0.9
  failures wins (ties: the scale nearer 0.5), and it must fail strictly less than ``fuse`` at night,
  else the set picks nothing; each pick is reported on the other set (clean and night fail %,
  pairs fixed / broken, one-sided exact McNemar of "fails less often").

    python benchmarks/multiscale_fuse.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/cheapfuse/mem-mich
    python benchmarks/multiscale_fuse.py members ../shared/data/stromovka --out /work/runs/cheapfuse/mem-strom
    python benchmarks/multiscale_fuse.py screen michigan=/work/runs/cheapfuse/mem-mich stromovka=/work/runs/cheapfuse/mem-strom \
        --json docs/results/multiscale-fuse.json   # and multiscale-fuse-screen.json beside it

The member folders are those of ``benchmarks/cheap_fuse.py`` (today's members as ``fuse`` runs them,
and ``grief-xfeat`` at scale 0.4); ``members`` adds the other scales there, computed the same way.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cheap_fuse import CONDITIONS, THRESHOLD, _store, load, mcnemar_worse, xfeat_key, xfeat_pair_rows

SCALES = (0.4, 0.35, 0.3, 0.25)
TODAY = "grief-star-brief|grief-xfeat:scale=0.5;runtime=onnx|snn-xfeat"


def spec_of(scale: float | None) -> str:
    return TODAY if scale is None else f"{TODAY}|grief-xfeat:scale={scale:g};runtime=onnx"


def members(args: argparse.Namespace) -> None:
    from night_members import Images

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    base = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    for cond in CONDITIONS:
        ds = base if cond == "clean" else with_condition(base, "night", severity=0.9)
        pairs = [p for p in ds.pairs if p.gt_shift is not None]
        images = Images()
        for scale in SCALES:
            path = args.out / cond / f"{xfeat_key(scale, 1600)}.pkl"
            if not path.exists():
                start = time.time()
                xfeat_rows, _ = xfeat_pair_rows(scale, 1600, pairs, images)
                _store(path, xfeat_rows, time.time() - start)
            print(f"{cond:>10} {path.name}", flush=True)


def fused_failures(folder: Path, scale: float | None) -> dict[str, bool]:
    from common import is_failure
    from night_fusion import MemoFusion, fuse_all

    stored = [load(folder / "star-n1600.pkl"), load(folder / f"{xfeat_key(0.5, 1600)}.pkl"), load(folder / "snn-xfeat-s0.5.pkl")]
    if scale is not None:
        stored.append(load(folder / f"{xfeat_key(scale, 1600)}.pkl"))
    fused = fuse_all(MemoFusion(members=spec_of(scale)), stored)
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g, _) in fused.items()}


def pick(counts: dict[float | None, dict[str, int]]) -> float | None:
    """The rule (fixed before any fused result): see the module docstring; None: no pick."""
    today = counts[None]
    eligible = [s for s in SCALES if counts[s]["clean"] <= today["clean"] and counts[s]["night-0.9"] < today["night-0.9"]]
    return min(eligible, key=lambda s: (counts[s]["night-0.9"], 0.5 - s)) if eligible else None


def mcnemar_better(base: list[bool], other: list[bool]) -> tuple[int, int, float]:
    """Pairs fixed and broken by ``other`` and the one-sided exact McNemar p of H1: ``other`` fails
    less often (cheap_fuse's test with the roles swapped)."""
    broken, fixed, p = mcnemar_worse(other, base)
    return fixed, broken, p


def paired(base: dict[str, bool], other: dict[str, bool]) -> tuple[list[bool], list[bool], int, int, float]:
    """Two methods' failure flags (pair id -> failed) in one pair order, the pairs ``other`` fixes
    and breaks, and the one-sided McNemar p of "``other`` fails less often"."""
    ids = sorted(base)
    b, o = [base[i] for i in ids], [other[i] for i in ids]
    return b, o, *mcnemar_better(b, o)


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine, named_folders

    started = machine()
    roots = named_folders(args.sets)
    flags = {n: {c: {s: fused_failures(Path(r) / c, s) for s in (None, *SCALES)} for c in CONDITIONS} for n, r in roots.items()}
    counts = {n: {s: {c: sum(flags[n][c][s].values()) for c in CONDITIONS} for s in (None, *SCALES)} for n in flags}
    screen_rows = [
        {
            "dataset": n,
            "fourth_member": "none (today's fuse)" if s is None else f"grief-xfeat:scale={s:g}",
            **{f"{c}_fail_pct": 100.0 * counts[n][s][c] / len(flags[n][c][s]) for c in CONDITIONS},
            **{f"{c}_failures": counts[n][s][c] for c in CONDITIONS},
        }
        for n in flags
        for s in (None, *SCALES)
    ]
    lodo_rows = []
    for tune in flags:
        chosen = pick(counts[tune])
        for report in (r for r in flags if r != tune):
            for c in CONDITIONS:
                today = flags[report][c][None]
                base, other, fixed, broken, p = paired(today, today if chosen is None else flags[report][c][chosen])
                lodo_rows.append(
                    {
                        "tuned_on": tune,
                        "reported_on": report,
                        "condition": c,
                        "pick": "none" if chosen is None else f"grief-xfeat:scale={chosen:g}",
                        "n": len(base),
                        "fail_pct_fuse": 100.0 * float(np.mean(base)),
                        "fail_pct_pick": 100.0 * float(np.mean(other)),
                        "fixed": fixed,
                        "broken": broken,
                        "p_better": p,
                    }
                )
    for row in screen_rows + lodo_rows:
        print(row, flush=True)
    finish("multiscale-fuse", {"rows": lodo_rows}, args.json, started)
    if args.json:
        finish("multiscale-fuse-screen", {"rows": screen_rows}, str(args.json).replace(".json", "-screen.json"), started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="step", required=True)
    m = sub.add_parser("members")
    m.add_argument("dataset")
    m.add_argument("--protocol")
    m.add_argument("--out", type=Path, required=True)
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs="+", help="NAME=MEMBER_FOLDER")
    s.add_argument("--json")
    args = parser.parse_args()
    members(args) if args.step == "members" else screen(args)


if __name__ == "__main__":
    main()
