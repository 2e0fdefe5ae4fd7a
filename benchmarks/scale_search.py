"""``fuse``'s evidence summed over three scales of the live image (issues 21 and 22: Stromovka's day failures).

The robot that took a live image was rarely exactly where the map image was taken (GRIEF's Stromovka places are
"sometimes more than 2 m apart"), so the scene is larger or smaller in one image; docs/robustness.md ("Off along the
path") measured that 6 % of scale takes ``fuse`` from 7 to 13 Stromovka failures. A throw-away pilot there (the live
image at five scales 1/1.1..1.1, the most confident answer kept) left Stromovka at 7 clean failures while an oracle
over the five would fail on 3. This screen sums instead of choosing: each of ``fuse``'s three members is run on the
live image at the scales 1/1.05, 1 and 1.05 (about its centre, bilinear, border replicated), and the nine estimates
are fused on one shift axis with equal weights by ``fuse``'s own fusion (``FusedAligner.fuse``), so a scale whose
matches agree adds a sharp peak and the others spread. The scales were fixed from the map spacing (a map image every
metre keeps a robot within half a metre of one, about 5 % at 10 m), after the pilot above was seen.

The rule, fixed and committed before any run on the sets (only a 3-pair smoke test of both steps had run): measured
on both sets (Michigan all-pairs 330, Stromovka 101), clean and night 0.9 (condition seed 0). Nothing is chosen, so
both sets are report sets. It becomes a candidate for the default only if on BOTH sets its clean failures are fewer
than ``fuse``'s (2 / 7) and its night-0.9 failures are no more than ``fuse``'s (12 / 20); either way the docs report
it, and a candidate would then still need the robustness grid and the latency benchmark (three live preparations a
frame). Reported beside it, not part of the rule: the oracle over the three scales (the pairs no scale's fused
answer gets right).

    python benchmarks/scale_search.py members ../shared/data/stromovka --out /work/runs/scales/strom
    python benchmarks/scale_search.py members ../shared/data/michigan --protocol all-pairs --out /work/runs/scales/mich
    python benchmarks/scale_search.py screen michigan=/work/runs/scales/mich stromovka=/work/runs/scales/strom \\
        --json docs/results/scale-search.json

Replication at condition seed 1, fixed and committed before any run at that seed (the seed-0 grid above had been
seen): the grid's 18 cells rendered with ``--condition-seed 1`` (other noise, torch spots, blur directions, glare
positions of the same pairs) on both sets. The sum replicates if, over the renditions of each set, it fails no more
often than ``fuse`` and, on at least one set, less often with a one-sided exact McNemar p < 0.05 (renditions as the
unit; the interval with the pairs resampled reported beside). Reported either way; no default change follows from it
alone (three times the cost per frame).

    python benchmarks/scale_search.py members ../shared/data/michigan --protocol all-pairs --condition-seed 1 \\
        --conditions $C --out /work/runs/scales/mich-seed1      # and stromovka into /work/runs/scales/strom-seed1
    python benchmarks/scale_search.py screen michigan=/work/runs/scales/mich-seed1 stromovka=/work/runs/scales/strom-seed1 \\
        --beside $C --json docs/results/scale-search-seed1.json

A control, not part of any rule (after the replication): ``--views shift`` sums three copies of the live image at
scale 1, two of them moved by half a pixel right-down and left-up (bilinear: the resampling and the ensemble without
the scale; the truth moves by at most 0.5 px), on Michigan's clean pairs and the grid's cells where the sum gained most:

    python benchmarks/scale_search.py members ../shared/data/michigan --protocol all-pairs --views shift \\
        --conditions clean glare-0.9 glare-0.6 motion-blur-0.6 motion-blur-0.3 --out /work/runs/scales/mich-shift
    python benchmarks/scale_search.py screen michigan=/work/runs/scales/mich-shift \\
        --beside clean glare-0.9 glare-0.6 motion-blur-0.6 motion-blur-0.3 --json docs/results/scale-search-shift.json

The option built since, ``fuse:scales=1.05`` (``tralign.methods.fusion``), against this offline sum on 20 Stromovka
pairs, clean and night 0.9:

    tralign evaluate ../shared/data/stromovka --limit 20 --condition clean --condition night --severity 0.9 -m fuse \\
        -m fuse:scales=1.05 -o /work/runs/scales/check-strom --threads 1 -q
    python benchmarks/scale_search.py check /work/runs/scales/check-strom /work/runs/scales/strom \\
        --json docs/results/scale-search-check.json

Beside the rule, not part of it: the robustness grid's other cells (``--conditions`` with every condition at 0.3,
0.6 and 0.9 in the members step, then ``screen --beside`` those conditions --json docs/results/scale-search-grid.json).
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

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
SCALES = (1 / 1.05, 1.0, 1.05)
MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5;runtime=onnx", "snn-xfeat")


#: the control's views (``--views shift``): no scale, the live image moved by these (x, y) px, bilinear, in
#: :data:`SCALES`' places (the middle one the image as given), so the same screen sums three resampled copies
SHIFTS = ((-0.5, -0.5), (0.0, 0.0), (0.5, 0.5))


def members(args: argparse.Namespace) -> None:
    """Per condition and pair: ``fuse``'s member estimates with the live image at each scale (compact rows)."""
    from geometry import shifted, warped
    from lighterglue_fuse import _save
    from night_members import Images, compact, condition_pairs

    from tralign.evaluation.executors import set_up_evaluation_process
    from tralign.methods import make_method

    set_up_evaluation_process(1)
    fuse = make_method("fuse")
    for cond, pairs, folder in condition_pairs(args, args.conditions):
        path = folder / "members.pkl"
        stored: dict[str, Any] = pickle.loads(path.read_bytes()) if path.exists() else {"rows": {}, "views": args.views}
        if stored.get("views", "zoom") != args.views:
            raise SystemExit(f"{path} holds --views {stored.get('views', 'zoom')}, not {args.views}: use another --out")
        images, maps = Images(), {}
        todo = [p for p in pairs if p.id not in stored["rows"]]
        for i, pair in enumerate(todo, 1):
            if pair.map_image.key not in maps:
                maps[pair.map_image.key] = fuse.prepare(images.get(pair.map_image, fuse.color))
            live = images.get(pair.live_image, fuse.color)
            per_scale = []
            for scale, shift in zip(SCALES, SHIFTS, strict=True):
                view = warped(live, "zoom", scale) if args.views == "zoom" else shifted(live, shift)
                ests = fuse.member_estimates(maps[pair.map_image.key], fuse.prepare(view))
                per_scale.append([compact(e) for e in ests])
            stored["rows"][pair.id] = {"gt": pair.gt_shift, "scales": per_scale}
            if i % 10 == 0 or i == len(todo):
                _save(path, stored)
                print(f"{cond:>10} {i}/{len(todo)} pairs", flush=True)


SUMMED = "three scales summed"


def fused_answers(folder: Path, cond: str) -> dict[str, dict[str, tuple[float | None, float]]]:
    """candidate -> pair id -> (fused shift, gt): each scale alone (``scale 1.000 alone`` is today's ``fuse``) and the
    nine estimates summed (:data:`SUMMED`)."""
    from night_fusion import MemoFusion, to_estimate

    rows = pickle.loads((folder / cond / "members.pkl").read_bytes())["rows"]
    three = MemoFusion(members="|".join(MEMBERS))
    nine = MemoFusion(members="|".join(MEMBERS * len(SCALES)))
    out: dict[str, dict[str, tuple[float | None, float]]] = {f"scale {s:.3f} alone": {} for s in SCALES}
    out[SUMMED] = {}
    for pid, row in rows.items():
        ests = [[to_estimate(r) for r in scale] for scale in row["scales"]]
        for s, scale_ests in zip(SCALES, ests, strict=True):
            out[f"scale {s:.3f} alone"][pid] = (three.fuse(scale_ests).shift, row["gt"])
        out[SUMMED][pid] = (nine.fuse([e for scale in ests for e in scale]).shift, row["gt"])
    return out


def check(args: argparse.Namespace) -> None:
    """The offline sum against a real ``tralign evaluate`` of ``fuse`` and ``fuse:scales=1.05``, pair by pair."""
    from lighterglue_fuse import check_against_run

    check_against_run(
        args.run,
        {"fuse": "fuse", "summed": "fuse:scales=1.05"},
        lambda key, cond: fused_answers(args.members, cond)["scale 1.000 alone" if key == "fuse" else SUMMED],
        list(CONDITIONS),
        {"fuse": "fuse", "summed": "fuse:scales=1.05 (three scales summed)"}.__getitem__,
        "scale-search-check",
        args.json,
    )


def fused_failures(folder: Path, cond: str) -> dict[str, dict[str, bool]]:
    """candidate -> pair id -> failed (:func:`fused_answers`)."""
    return {k: {p: is_failure(sh, g, THRESHOLD) for p, (sh, g) in v.items()} for k, v in fused_answers(folder, cond).items()}


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine, named_folders
    from guided_member import compared

    started = machine()
    table, verdict = [], {}
    # set -> fuse's failures, the sum's and the pair each rendition is of, over every synthetic cell
    grid: dict[str, tuple[list[bool], list[bool], list[str]]] = {}
    for name, folder in named_folders(args.sets).items():
        for cond in args.beside or CONDITIONS:
            flags = fused_failures(folder, cond)
            if cond != "clean":
                ids = sorted(flags["scale 1.000 alone"])
                grid.setdefault(name, ([], [], []))[0].extend(flags["scale 1.000 alone"][p] for p in ids)
                grid[name][1].extend(flags[SUMMED][p] for p in ids)
                grid[name][2].extend(p.split("@")[0] for p in ids)
            base = flags["scale 1.000 alone"]  # today's fuse
            oracle = sum(all(flags[f"scale {s:.3f} alone"][p] for s in SCALES) for p in base)
            for candidate, fails in flags.items():
                cmp = compared(base, fails)
                table.append(
                    {
                        "dataset": name,
                        "condition": cond,
                        "candidate": "fuse (scale 1: today's)" if candidate == "scale 1.000 alone" else candidate,
                        "n": cmp["n"],
                        "failures": cmp["failures"],
                        "failures_fuse": cmp["failures_base"],
                        "fixed": cmp["fixed"],
                        "broken": cmp["broken"],
                        "p_better": cmp["p_better"],
                        "no scale right (oracle)": oracle,
                    }
                )
            summed = sum(flags[SUMMED].values())
            verdict[(name, cond)] = summed < sum(base.values()) if cond == "clean" else summed <= sum(base.values())
    for row in table:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    if args.beside:
        from lighterglue_fuse import mcnemar_better

        rows = [r for r in table if r["candidate"] == SUMMED]
        kinds = {
            pickle.loads(p.read_bytes()).get("views", "zoom")
            for f in named_folders(args.sets).values()
            for p in f.glob("*/members.pkl")
        }
        if kinds == {"shift"}:  # the control: three copies at scale 1, not three scales
            rows = [{**r, "candidate": "three half-pixel-moved copies summed (control)"} for r in rows]
        for name, (base, summed, pair_of) in grid.items():
            fixed, broken, p = mcnemar_better(base, summed)
            low, high = _pair_bootstrap(base, summed, pair_of)
            rows.append(
                {
                    "dataset": name,
                    "condition": "every synthetic cell (renditions)",
                    "candidate": rows[0]["candidate"] if rows else SUMMED,
                    "n": len(base),
                    "failures": int(sum(summed)),
                    "failures_fuse": int(sum(base)),
                    "fixed": fixed,
                    "broken": broken,
                    "p_better": p,
                    "no scale right (oracle)": None,
                    "difference in points (95 % CI by pair)": (
                        f"{100 * (sum(summed) - sum(base)) / len(base):+.2f} [{low:+.2f}, {high:+.2f}]"
                    ),
                }
            )
            print(rows[-1], flush=True)
        totals = [r for r in rows if r["condition"] == "every synthetic cell (renditions)"]
        # the seed-1 replication's rule (module docstring), read off the totals of whichever grid this is
        met = all(r["failures"] <= r["failures_fuse"] for r in totals) and any(r["p_better"] < 0.05 for r in totals)
        print(f"replication rule met over this grid: {met}")
        finish("scale-search-grid", {"rows": rows, "part_of_the_rule": False, "replication_rule_met": met}, args.json, started)
        return
    candidate = all(verdict.values())
    print(f"candidate for the default: {candidate}")
    finish("scale-search", {"rows": table, "candidate_for_default": candidate}, args.json, started)


def _pair_bootstrap(base: list[bool], other: list[bool], pair_of: list[str], draws: int = 2000) -> tuple[float, float]:
    """95 % interval of the failure-rate difference (other - base, in points) with the pairs resampled, each with all its
    renditions: the cells of one pair are not independent (Michigan's 330 pairs share 60 images besides)."""
    import numpy as np

    pairs = sorted(set(pair_of))
    index = {p: i for i, p in enumerate(pairs)}
    diff = np.zeros(len(pairs))
    for b, o, p in zip(base, other, pair_of, strict=True):
        diff[index[p]] += int(o) - int(b)
    rng = np.random.default_rng(0)
    sums = np.array([diff[rng.integers(0, len(pairs), len(pairs))].sum() for _ in range(draws)])
    low, high = np.percentile(100 * sums / len(base), [2.5, 97.5])
    return float(low), float(high)


def main() -> None:
    from night_members import members_step

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="step", required=True)
    m = members_step(sub)
    m.add_argument("--conditions", nargs="+", default=list(CONDITIONS), help="clean or NAME-SEVERITY, e.g. fog-0.9")
    m.add_argument("--condition-seed", type=int, default=0, help="seed of the renditions (the replication: 1)")
    m.add_argument("--views", choices=("zoom", "shift"), default="zoom", help="shift: the control, no scale (SHIFTS)")
    s = sub.add_parser("screen")
    s.add_argument("sets", nargs="+", help="NAME=FOLDER of the members step")
    s.add_argument("--beside", nargs="+", help="instead: these stored conditions, not part of the rule")
    s.add_argument("--json")
    c = sub.add_parser("check", help="the offline sum against a real evaluate of fuse:scales=1.05")
    c.add_argument("run", type=Path)
    c.add_argument("members", type=Path, help="the members step's folder of the same set")
    c.add_argument("--json")
    args = parser.parse_args()
    {"members": members, "screen": screen, "check": check}[args.step](args)


if __name__ == "__main__":
    main()
