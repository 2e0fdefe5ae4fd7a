"""Leave-one-data-set-out choice of the default fusion (docs/night.md), from stored member estimates.

    python benchmarks/night_lodo.py stromovka=/work/runs/rm/mem-strom michigan=/work/runs/rm/mem-mich --out docs/results/night

For each data set T the rule of docs/night.md (``night_select.choose``) picks one candidate on T
alone; the pick is reported on the other set R beside today's ``fuse`` (same members, fixed
weights, ``share``), per condition: failure rates, a 95 % paired-bootstrap interval of the
difference (2,000 resamples of R's pairs, seed 0) and a one-sided exact McNemar test (H1: the
pick fails less often). If the two picks differ, the default takes only the components both
picked (a member's ``+lit``, the weighting, the normalisation), the rest as in today's ``fuse``.

Writes ``<out>-lodo-<T>-to-<R>.json`` (the directional rows), ``<out>-select-<T>.json`` (every candidate's
rates and score on T; an existing one is read, not recomputed: delete it after new members),
``<out>-lit-<T>.json`` (each member with and without ``+lit``, every condition) and, where stored,
``<out>-screen-<T>.json`` (other modifiers on single members).
Failure: ``|error| > 35 px`` or no estimate.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from night_fusion import THRESHOLD, MemoFusion, fuse_all, load_members
from night_select import BASE, CONDITIONS, choose, score_all

SCREEN = ("+gamma", "+clahe", "+denoise:method=median,floor=0", "+denoise:method=nlm,floor=0,sigma=8", "+illuminv")


def failures(root: Path, cond: str, members: list[str], weighting: str | None, normalise: str = "share") -> dict[str, bool]:
    """pair id -> failed, for one member (``weighting=None``) or a fusion of stored members."""
    from common import is_failure

    stored = load_members(root / cond, members)
    if stored is None:
        raise SystemExit(f"{root / cond}: {members} not stored")
    if weighting is None:
        return {pid: is_failure(r["shift"], r["gt"], THRESHOLD) for pid, r in stored[0].items()}
    fused = fuse_all(MemoFusion(members="|".join(members), weighting=weighting, normalise=normalise), stored)
    return {pid: is_failure(s, g, THRESHOLD) for pid, (s, g, _) in fused.items()}


def compare(base: dict[str, bool], other: dict[str, bool], names: tuple[str, str], seed: int = 0) -> dict[str, Any]:
    """Failure rates (%), the paired-bootstrap 95 % interval of ``other - base`` and the one-sided McNemar p."""
    from scipy.stats import binomtest

    ids = sorted(base)
    a = np.array([base[i] for i in ids], float)
    b = np.array([other[i] for i in ids], float)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(ids), size=(2000, len(ids)))
    diffs = 100 * (b[draws].mean(axis=1) - a[draws].mean(axis=1))
    better, worse = int(np.sum((a == 1) & (b == 0))), int(np.sum((a == 0) & (b == 1)))
    p = binomtest(better, better + worse, 0.5, alternative="greater").pvalue if better + worse else 1.0
    return {
        "n": len(ids),
        f"{names[0]} fail %": round(100 * a.mean(), 1),
        f"{names[1]} fail %": round(100 * b.mean(), 1),
        "difference (95 % CI)": f"[{np.percentile(diffs, 2.5):+.1f}, {np.percentile(diffs, 97.5):+.1f}]",
        "fixed / broken": f"{better} / {worse}",
        "p (one-sided)": round(float(p), 3),
    }


def label(row: dict[str, Any]) -> str:
    members = row["members"].split("|")
    parts = [] if members == list(BASE) else ["members=" + "|".join(m.replace("+", "&") for m in members)]
    parts += [f"weighting={row['weighting']}"] if row["weighting"] != "fixed" else []
    parts += [f"normalise={row['normalise']}"] if row["normalise"] != "share" else []
    return "fuse" + (":" + ",".join(parts) if parts else "")


def agreed(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The components both picks share; every other one as in today's fuse."""
    members = [
        ma if ma == mb else base for ma, mb, base in zip(a["members"].split("|"), b["members"].split("|"), BASE, strict=True)
    ]
    return {
        "members": "|".join(members),
        "weighting": a["weighting"] if a["weighting"] == b["weighting"] else "fixed",
        "normalise": a["normalise"] if a["normalise"] == b["normalise"] else "share",
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sets", nargs=2, help="NAME=ROOT of night_members.py output, twice")
    parser.add_argument("--out", type=Path, required=True, help="file stem")
    parser.add_argument("--wait", type=float, default=0.0, help="poll every WAIT s for members not stored yet")
    args = parser.parse_args()
    roots = {name: Path(root) for name, root in (s.split("=", 1) for s in args.sets)}
    picks = {}
    for name, root in roots.items():
        path = Path(f"{args.out}-select-{name}.json")  # kept: scoring 48 candidates is the slow part
        rows = json.loads(path.read_text())["candidates"] if path.exists() else score_all(root, args.wait)
        best, _ = choose(rows)
        picks[name] = best
        path.write_text(json.dumps({"root": str(root), "chosen": best, "today": rows[0], "candidates": rows}, indent=1) + "\n")
        print(f"tuned on {name}: {label(best)} (score {best['score']:.2f}, today {rows[0]['score']:.2f})", flush=True)
    for tuned, reported in (tuple(roots), tuple(reversed(list(roots)))):
        pick, lodo = picks[tuned], []
        for cond in CONDITIONS:
            today = failures(roots[reported], cond, list(BASE), "fixed")
            chosen = failures(roots[reported], cond, pick["members"].split("|"), pick["weighting"], pick["normalise"])
            lodo.append({"condition": cond, "pick": label(pick), **compare(today, chosen, ("fuse", "pick"))})
            print(tuned, "->", reported, lodo[-1], flush=True)
        write(f"{args.out}-lodo-{tuned}-to-{reported}.json", lodo, {"tuned_on": tuned, "reported_on": reported, "pick": pick})
    names = list(roots)
    final = agreed(picks[names[0]], picks[names[1]])
    same = label(picks[names[0]]) == label(picks[names[1]])
    print("picks agree:" if same else "picks differ; components both chose:", label(final))
    for name, root in roots.items():
        lit = []
        for member in BASE:
            for cond in CONDITIONS:
                plain, with_lit = (failures(root, cond, [spec], None) for spec in (member, member + "+lit"))
                lit.append({"member": member, "condition": cond, **compare(plain, with_lit, ("plain", "+lit"))})
        write(f"{args.out}-lit-{name}.json", lit, {"dataset": name})
        screen = []
        for member in BASE:
            for mod in SCREEN:
                for cond in ("clean", "night-0.9"):
                    if load_members(root / cond, [member + mod]) is None:
                        continue
                    plain, other = (failures(root, cond, [spec], None) for spec in (member, member + mod))
                    screen.append(
                        {"member": member, "modifier": mod, "condition": cond, **compare(plain, other, ("plain", "modified"))}
                    )
        if screen:
            write(f"{args.out}-screen-{name}.json", screen, {"dataset": name})


def write(path: str, rows: list[dict[str, Any]], extra: dict[str, Any]) -> None:
    """The shape of a benchmark JSON (``rows``), which docs/hooks.py's bench-table renders."""
    Path(path).write_text(json.dumps({"benchmark": "night-lodo", **extra, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
