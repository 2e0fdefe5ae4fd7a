"""``+mimic`` (the map given the live image's tone curve) chosen on one set, reported on the other (issue 21).

Glare is most of the robustness grid's headroom (docs/night.md, "Over the whole robustness grid"),
and what a glared image keeps is its clip contours (docs/glare.md). ``+mimic``
(``tralign.methods.mimic``) re-tones the map image onto the live image's histogram when the live
image is glared, so that the map clips where the live image does.

**Screen 1** (rule committed in 467cf03 before its grid runs; gate: the clipped test alone, at
least 1 % of the live image's grey pixels at 250 or above). Seen before it: every plain member's and
``fuse``'s failures per cell (docs/results/grid-headroom.json) and a pilot of the *ungated* form on
the three members at glare 0.9 on both sets and clean on Stromovka (glare 0.9 STAR/BRIEF 49 -> 56 /
82 -> 78, Stromovka / Michigan; XFeat votes 58 -> 50 / 49 -> 45; Siamese 69 -> 57 / 99 -> 52;
Stromovka clean 19 -> 22, 10 -> 11, 12 -> 13). Outcome on Stromovka: the clipped test opens on clean
winter images (snow, sky), every member loses clean pairs (STAR/BRIEF 19 -> 20, XFeat votes 10 -> 12,
Siamese 12 -> 13), so by the rule Stromovka picks no member, the intersection is empty and nothing is
built; its Michigan runs were stopped unfinished (they could not change the outcome).

**Screen 2** (this rule, committed before any run of it; seen before it, in addition: screen 1's
Stromovka results, members and the fused candidate with all three members): the gate is
``+deglare``'s whole glare test, fixed in docs/glare.md before either screen: clipped share >= 1 %
**and** floor >= ``floor``, with each set's floor rule (largest clean floor rounded up: Michigan
0.005, Stromovka 0.004). Everything else as screen 1:

* members: ``grief-star-brief``, ``grief-xfeat:scale=0.5``, ``snn-xfeat`` (``fuse``'s), each plain
  (the robustness grid's run) or with ``+mimic:floor=F_T``, ``F_T`` the tuning set's floor;
* on the tuning set T, a member takes ``+mimic`` if, over T's 19 grid cells (clean and the six
  conditions at 0.3, 0.6, 0.9), it fails on fewer renditions than the plain member, and its clean
  failures are no more than the plain member's;
* each pick is reported on the other set R with ``F_T``, per cell: failures, renditions fixed /
  broken, one-sided exact McNemar p (H1: fewer failures), and over the grid;
* the fused candidate is ``fuse`` whose members carry ``&mimic`` where **both** sets picked it for
  that member (none: nothing is built), reported on each R with ``F_T``. It **replaces the default**
  only if on both sets its clean failures are no more than today's ``fuse``'s, its grid failures are
  fewer, no cell fails on more than one rendition more than ``fuse``, and on at least one set the
  one-sided McNemar p over the grid's renditions is below 0.05 (renditions of one pair are not
  independent; the report's cluster bootstrap is the interval to read). The default's floor would
  then be 0.005, as ``+deglare``'s.

    bash benchmarks/mimic_lodo.sh     # the grid runs: members with both floors, then the fused candidates
    python benchmarks/mimic_lodo.py michigan=$B/michigan,$M/michigan stromovka=$B/stromovka,$M/stromovka \\
        --json docs/results/mimic-lodo.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import run_cell, run_failures, run_folders
from multiscale_fuse import paired

MEMBERS = ("grief-star-brief", "grief-xfeat:scale=0.5", "snn-xfeat")
GLARE = ("glare-s0.3", "glare", "glare-s0.9")
FLOOR = {"michigan": 0.005, "stromovka": 0.004}  # each set's floor rule, docs/glare.md


def modifier(tuning: str) -> str:
    return f"mimic:floor={FLOOR[tuning]:g}"


def other(name: str) -> str:
    return next(n for n in FLOOR if n != name)


def fused_spec(picked: set[str], tuning: str) -> str:
    """The ``fuse`` spec whose members in ``picked`` carry ``&mimic`` with the tuning set's floor."""
    return "fuse:members=" + "|".join(f"{m}&{modifier(tuning)}" if m in picked else m for m in MEMBERS)


def by_cell(flags: dict[str, bool]) -> dict[str, dict[str, bool]]:
    out: dict[str, dict[str, bool]] = {}
    for pid, failed in flags.items():
        out.setdefault(run_cell(pid), {})[pid] = failed
    return out


def compare(plain: dict[str, bool], other: dict[str, bool]) -> list[dict[str, Any]]:
    """Per cell and over the grid: failures of both, renditions fixed / broken, one-sided McNemar p (the common ids)."""
    common = sorted(set(plain) & set(other))
    plain, other = {i: plain[i] for i in common}, {i: other[i] for i in common}
    rows = []
    cells = by_cell(plain)
    for cell in [*sorted(cells, key=lambda c: (c != "clean", c)), "grid"]:
        ids = common if cell == "grid" else sorted(cells[cell])
        b, o, fixed, broken, p = paired({i: plain[i] for i in ids}, {i: other[i] for i in ids})
        counts = {"renditions": len(ids), "plain": sum(b), "mimic": sum(o), "fixed": fixed, "broken": broken, "p": p}
        rows.append({"cell": cell, **counts})
    return rows


def delta(plain: dict[str, bool], other: dict[str, bool]) -> dict[str, str]:
    return interval_cell(grid_interval(plain, other))


def interval_cell(interval: tuple[float, ...]) -> dict[str, str]:
    """A docs-table cell of ``grid_interval``'s difference and interval."""
    d, lo, hi = interval
    return {"grid Δ fail % [95 % CI]": f"{d:+.2f} [{lo:+.2f}, {hi:+.2f}]"}


def table_row(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One docs-table row of a comparison: clean, the glare cells and the grid as ``plain -> mimic``, the other cells
    that moved, the grid's fixed / broken and p."""
    cell = {r["cell"]: r for r in rows}
    moved = [
        f"{c} {r['plain']} -> {r['mimic']}"
        for c, r in cell.items()
        if c not in (*GLARE, "clean", "grid") and r["plain"] != r["mimic"]
    ]

    def counts(c: str) -> str:
        return f"{cell[c]['plain']} -> {cell[c]['mimic']}" if c in cell else "–"

    return {
        "clean": counts("clean"),
        **{label: counts(c) for label, c in zip(("glare 0.3", "glare 0.6", "glare 0.9"), GLARE, strict=True)},
        "other cells that moved": "; ".join(moved) or "none",
        "grid (19 cells)": counts("grid"),
        "fixed / broken": f"{cell['grid']['fixed']} / {cell['grid']['broken']}",
        "p (grid)": f"{cell['grid']['p']:.2g}",
    }


def grid_interval(plain: dict[str, bool], other: dict[str, bool], resamples: int = 999, seed: int = 0) -> tuple[float, ...]:
    """The grid's failure-rate difference (other - plain, percentage points) and its 95 % percentile interval, by a
    bootstrap over pairs: every rendition of one pair (its cells) resampled together, since they are not independent."""
    import numpy as np

    common = sorted(set(plain) & set(other))
    clusters: dict[str, list[str]] = {}
    for pid in common:
        clusters.setdefault(pid.split("@", 1)[0], []).append(pid)
    diff = np.array([sum(other[i] - plain[i] for i in ids) for ids in clusters.values()], float)
    size = np.array([len(ids) for ids in clusters.values()], float)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(diff), size=(resamples, len(diff)))
    boot = 100 * diff[draws].sum(axis=1) / size[draws].sum(axis=1)
    return 100 * diff.sum() / size.sum(), float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))


def pick(rows: list[dict[str, Any]]) -> bool:
    """The tuning rule: fewer grid failures, clean no worse."""
    grid = next(r for r in rows if r["cell"] == "grid")
    clean = next(r for r in rows if r["cell"] == "clean")
    return grid["mimic"] < grid["plain"] and clean["mimic"] <= clean["plain"]


def no_loss(rows: list[dict[str, Any]]) -> bool:
    """One set's part of a fused candidate's rule: clean no worse, grid fewer, no cell worse by more than one."""
    cell = {r["cell"]: r for r in rows}
    ok = cell["clean"]["mimic"] <= cell["clean"]["plain"] and cell["grid"]["mimic"] < cell["grid"]["plain"]
    return ok and all(r["mimic"] <= r["plain"] + 1 for r in rows if r["cell"] != "grid")


def confirmed_by_interval(rows_by_set: dict[str, list[dict[str, Any]]], intervals: dict[str, tuple[float, ...]]) -> bool:
    """The later screens' default rule: ``no_loss`` on every set and, on at least one, the upper end of the grid's
    pair-clustered interval (``grid_interval``) below zero."""
    return all(no_loss(rows) for rows in rows_by_set.values()) and any(hi < 0 for _, _, hi in intervals.values())


def fused_candidate(folders: dict[str, list[str]], spec: str, table: list[dict[str, Any]]) -> bool:
    """A fused candidate ``spec`` (run into each set's second folder) against the default ``fuse`` (its first):
    appends one table row per set and returns :func:`confirmed_by_interval`."""
    fused_rows, intervals = {}, {}
    for name, (plain_run, candidate_run) in folders.items():
        plain, fused = run_failures(plain_run, "fuse"), run_failures(candidate_run, spec)
        fused_rows[name], intervals[name] = compare(plain, fused), grid_interval(plain, fused)
        shown = spec.replace("|", " / ")  # a table cell cannot hold "|"
        table.append({"dataset": name, "method": shown, **table_row(fused_rows[name]), **delta(plain, fused), "picked": "–"})
    return confirmed_by_interval(fused_rows, intervals)


def confirmed(rows_by_set: dict[str, list[dict[str, Any]]]) -> bool:
    """The default rule for the fused candidate (module docstring)."""
    significant = any(next(r for r in rows if r["cell"] == "grid")["p"] < 0.05 for rows in rows_by_set.values())
    return all(no_loss(rows) for rows in rows_by_set.values()) and significant


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=PLAIN_RUN,MIMIC_RUN (robustness run folders of one data set)")
    parser.add_argument("--fused-specs", action="store_true", help="print the fused candidate to run on each set, and stop")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    folders = run_folders(args.sets, runs=2)
    member_rows, picks, table = [], {}, []
    for tuning in folders:
        picks[tuning] = set()
        for name, (plain_run, mimic_run) in folders.items():
            for member in MEMBERS:
                plain, modified = run_failures(plain_run, member), run_failures(mimic_run, f"{member}+{modifier(tuning)}")
                rows = compare(plain, modified)
                role = "tuning" if name == tuning else "reported"
                picked = role == "tuning" and pick(rows)
                if picked:
                    picks[tuning].add(member)
                member_rows += [{"tuned_on": tuning, "dataset": name, "role": role, "member": member, **r} for r in rows]
                label = {"tuned_on": tuning, "dataset": name, "role": role, "method": f"{member}+{modifier(tuning)}"}
                picked_cell = ("yes" if picked else "no") if role == "tuning" else "–"
                table.append({**label, **table_row(rows), **delta(plain, modified), "picked": picked_cell})
    both = set.intersection(*picks.values())
    specs = {name: fused_spec(both, other(name)) for name in folders} if both else {}
    if args.fused_specs:
        for name, spec in specs.items():
            print(f"{name} {spec}")
        return
    result: dict[str, Any] = {
        "picks": {n: sorted(p) for n, p in picks.items()},
        "members": member_rows,
        "fused": specs,
        "rows": table,
    }
    fused_rows: dict[str, list[dict[str, Any]]] = {}
    fused_delta: dict[str, dict[str, str]] = {}
    for name, spec in specs.items():
        plain_run, mimic_run = folders[name]
        try:
            plain, modified = run_failures(plain_run, "fuse"), run_failures(mimic_run, spec)
        except KeyError:
            continue
        fused_rows[name], fused_delta[name] = compare(plain, modified), delta(plain, modified)
    result["fused_rows"] = [{"dataset": n, "method": specs[n], **r} for n, rows in fused_rows.items() for r in rows]
    for name, rows in fused_rows.items():
        shown = specs[name].replace("|", " / ")  # a table cell cannot hold "|"
        label = {"tuned_on": other(name), "dataset": name, "role": "fused, against fuse", "method": shown}
        table.append({**label, **table_row(rows), **fused_delta[name], "picked": "–"})
    if specs and len(fused_rows) == len(folders):
        result["confirmed"] = confirmed(fused_rows)
    for row in member_rows:
        if row["cell"] in ("clean", "grid") or row["cell"].startswith("glare"):
            print(
                f"{row['tuned_on']:10s} {row['dataset']:10s} {row['member']:24s} {row['cell']:12s} {row['plain']:4d} -> "
                f"{row['mimic']:4d}  fixed {row['fixed']:3d} broken {row['broken']:3d}  p {row['p']:.3g}"
            )
    print("picks:", result["picks"], "fused:", specs, "confirmed:", result.get("confirmed"))
    finish("mimic_lodo", result, args.json, started)


if __name__ == "__main__":
    main()
