"""Member weights for glared live images, fitted on one set and reported on the other (issue 21).

Over the robustness grid most of the members' headroom is under glare (docs/night.md, "Over the
whole robustness grid"): at glare 0.9 ``fuse`` fails on 42 of Michigan's 330 pairs and 49 of
Stromovka's 101 where only 18 and 30 have no member right, and at 0.6 on 18 and 28 where 4 and 14
have none. Glare can be told without the truth: ``+deglare``'s floor gate with its clipped test
(at least 1 % of the pixels at 250 or more, ``passes_gate(..., clipped=0.01)``) is meant to open on
glare and not on fog, clean or night images. So: ``fuse`` with its own member weights where the
live image passes that gate, today's ``fuse`` elsewhere.

The rule, written and committed before any fused result of these weights was computed (seen
before: every member's and ``fuse``'s failures per cell and the oracle counts of
docs/results/grid-headroom.json, the veiled-head screen, night_weights.py's negative result):

* gate: the pair's live image (grey, as ``fuse`` loads it) passes ``passes_gate(gray, floor,
  clipped=0.01)`` with the floor rule of the tuning set T (Michigan 0.005, Stromovka 0.004:
  docs/glare.md), on both T and the reported set R;
* candidates: weights ``(w_star, w_xfeat, w_snn)`` in {0, 0.5, 1, 2}^3, not all 0 (63, equal weights
  among them), everything else today's ``fuse``, fused offline from stored member estimates
  (``night_fusion.MemoFusion``, the same answers as ``tralign evaluate -m fuse``) on gated pairs;
  the other pairs keep today's ``fuse``;
* on T, the fewest failures summed over its glare 0.3, 0.6 and 0.9 cells wins; ties: the smallest
  L1 distance of the weights normalised to sum 3 from (1, 1, 1), then the grid's order. It must
  fail strictly less often than equal weights there, else T picks nothing;
* each pick is reported on R in every cell where the gate opens on some live image (glare and, if
  the gate opens there, any other cell), against today's ``fuse`` on the same pairs: failures,
  pairs fixed / broken, one-sided exact McNemar p; and over R's three glare cells together;
* **confirmed** only if in neither direction the pick fails more often than ``fuse`` over R's
  glare cells together, at least one direction has p < 0.05 there, and no cell of either R fails
  on more than one pair more than ``fuse``. Then it is built into ``fuse`` as an option and
  re-measured with ``tralign robustness run``; otherwise nothing is built.

**Screen 2** (2026-12-18, this paragraph committed before its stores were made): the same rule,
gate, candidates and confirmation, with the members as the default ``fuse`` now runs them: the
XFeat votes and the Siamese curve compared with the map re-toned for a glared live image
(``fuse:mimic=0|1|1``, docs/glare.md), STAR/BRIEF as before (its stored estimates are screen 1's).
"Today's fuse" is then the new default. Seen before: screen 1's result and everything of
docs/glare.md's ``+mimic`` section (the members' and the fusion's failures per cell with
re-toning). Stores ``mem-mich-mimic`` / ``mem-strom-mimic``:

    $G members ../shared/data/stromovka --gates $W/gates-stromovka*.json --out $W/mem-strom-mimic --mimic
    $G members ../shared/data/michigan --protocol all-pairs --gates $W/gates-michigan*.json --out $W/mem-mich-mimic --mimic
    python benchmarks/glare_weights.py screen --suffix -mimic --json docs/results/glare-weights-mimic.json

(``members`` stores STAR/BRIEF too when it is missing; screen 2 links screen 1's copy instead.)

    # 1. which live images pass the gate, every cell (the floor of the other set)
    python benchmarks/glare_weights.py gates ../shared/data/stromovka --floor 0.005 --json /work/runs/glarew/gates-stromovka.json
    python benchmarks/glare_weights.py gates ../shared/data/michigan --protocol all-pairs --floor 0.004 \\
        --json /work/runs/glarew/gates-michigan.json
    # and at each set's own floor, for its tuning (gates-<set>-own.json)
    # 2. today's three members stored, on every cell where a gate opens
    python benchmarks/glare_weights.py members ../shared/data/stromovka --gates /work/runs/glarew/gates-stromovka*.json \\
        --out /work/runs/glarew/mem-strom
    python benchmarks/glare_weights.py members ../shared/data/michigan --protocol all-pairs \\
        --gates /work/runs/glarew/gates-michigan*.json --out /work/runs/glarew/mem-mich
    # 3. the rule in both directions
    python benchmarks/glare_weights.py screen --json docs/results/glare-weights.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")


sys.path.insert(0, str(Path(__file__).resolve().parent))
from night_weights import GRID, KEYS  # the 63 weights; today's members as fuse runs them

RUNS = Path("/work/runs/glarew")
FLOORS = {"michigan": 0.005, "stromovka": 0.004}  # each set's floor rule (docs/glare.md)
OTHER = {"michigan": "stromovka", "stromovka": "michigan"}
STORES = {"michigan": "mem-mich", "stromovka": "mem-strom"}
CLIPPED = 0.01
CONDITIONS = ("night", "transition", "fog", "motion-blur", "glare", "jpeg")
SEVERITIES = (0.3, 0.6, 0.9)
GLARE_CELLS = ("glare-0.3", "glare-0.6", "glare-0.9")
EQUAL = (1.0, 1.0, 1.0)


def cell_of(pair_id: str) -> str:
    """``glare-0.3`` for ``<id>@glare-s0.3``, ``glare-0.6`` for ``<id>@glare`` (the default severity)."""
    from common import run_cell

    cell = run_cell(pair_id)
    if cell == "clean":
        return cell
    return cell.replace("-s", "-") if "-s" in cell else f"{cell}-0.6"


def views(dataset: str, protocol: str | None) -> list[tuple[str, Any]]:
    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition

    base = open_dataset(dataset, **({"protocol": protocol} if protocol else {}))
    out = [("clean", base)]
    out += [(f"{c}-{s:g}", with_condition(base, c, severity=s)) for c in CONDITIONS for s in SEVERITIES]
    return out


def write_gates(dataset: str, protocol: str | None, floor: float, clipped: float, json_path: str | Path) -> None:
    """pair id (as the run folders name it) -> whether the live image passes ``+deglare``'s gate, every cell."""
    from tralign.images import to_gray
    from tralign.methods.glare import passes_gate

    out: dict[str, bool] = {}
    opened: dict[str, int] = {}
    for cell, ds in views(dataset, protocol):
        for p in ds.pairs:
            img = p.live_image.load(color=False)
            out[p.id] = bool(passes_gate(img if img.ndim == 2 else to_gray(img), floor, clipped=clipped))
            opened[cell] = opened.get(cell, 0) + int(out[p.id])
    print(json.dumps(opened, indent=1))
    Path(json_path).parent.mkdir(parents=True, exist_ok=True)
    record = {"floor": floor, "clipped": clipped, "gates": out, "opened_per_cell": opened}
    Path(json_path).write_text(json.dumps(record) + "\n")


def gates(args: argparse.Namespace) -> None:
    write_gates(args.dataset, args.protocol, args.floor, CLIPPED, args.json)


def members(args: argparse.Namespace) -> None:
    from cheap_fuse import _store, star_member, xfeat_pair_rows
    from night_members import Images, run_one

    from tralign.evaluation.executors import set_up_evaluation_process

    set_up_evaluation_process(1)
    wanted = set(GLARE_CELLS)
    for path in args.gates:
        wanted |= {c for c, n in json.loads(Path(path).read_text())["opened_per_cell"].items() if n > 0}
    for cell, ds in views(args.dataset, args.protocol):
        if cell not in wanted:
            continue
        pairs = [p for p in ds.pairs if p.gt_shift is not None]
        folder = args.out / cell
        folder.mkdir(parents=True, exist_ok=True)
        images = Images()
        start = time.time()
        if not (folder / f"{KEYS[0]}.pkl").exists():
            _store(folder / f"{KEYS[0]}.pkl", run_one(star_member(1600), pairs, None, images)["rows"], time.time() - start)
        if not (folder / f"{KEYS[1]}.pkl").exists():
            xfeat_rows, snn_rows = xfeat_pair_rows(0.5, 1600, pairs, images, mimic=args.mimic)
            _store(folder / f"{KEYS[2]}.pkl", snn_rows, time.time() - start)
            _store(folder / f"{KEYS[1]}.pkl", xfeat_rows, time.time() - start)
        print(f"{cell:>18} {len(pairs)} pairs stored in {time.time() - start:.0f} s", flush=True)


def fused_flags(folder: Path) -> dict[tuple[float, ...], dict[str, bool]]:
    """weights -> pair id -> failed, every candidate, every stored cell of one set (night_weights' fusion per cell)."""
    from night_weights import failures

    out: dict[tuple[float, ...], dict[str, bool]] = {w: {} for w in GRID}
    for cell_dir in sorted(p for p in folder.iterdir() if p.is_dir()):
        for w, flags in failures(folder, cell_dir.name).items():
            out[w].update(flags)
    return out


def with_weights(flags: dict, gate: dict[str, bool], w: tuple[float, ...] | None) -> dict[str, bool]:
    """Today's fuse, and the pick's fusion on the gated pairs."""
    if w is None:
        return dict(flags[EQUAL])
    return {pid: flags[w][pid] if gate.get(pid, False) else flags[EQUAL][pid] for pid in flags[EQUAL]}


def pick(flags: dict, gate: dict[str, bool]) -> tuple[float, ...] | None:
    from night_weights import distance_from_equal

    glare = [pid for pid in flags[EQUAL] if cell_of(pid) in GLARE_CELLS]
    count = {w: sum(with_weights(flags, gate, w)[pid] for pid in glare) for w in GRID}
    best = min(GRID, key=lambda w: (count[w], distance_from_equal(w), GRID.index(w)))
    return best if count[best] < count[EQUAL] else None


def screen(args: argparse.Namespace) -> None:
    from common import finish, machine
    from multiscale_fuse import paired

    started = machine()
    stores = {name: f"{folder}{args.suffix}" for name, folder in STORES.items()}
    flags = {name: fused_flags(RUNS / stores[name]) for name in stores}
    rows = []
    for tune, report in itertools.permutations(STORES):
        own_gate = json.loads((RUNS / f"gates-{tune}-own.json").read_text())["gates"]
        chosen = pick(flags[tune], own_gate)
        gate = json.loads((RUNS / f"gates-{report}.json").read_text())["gates"]
        today = with_weights(flags[report], gate, None)
        new = with_weights(flags[report], gate, chosen)
        by_cell: dict[str, list[str]] = {}
        for pid in today:
            by_cell.setdefault(cell_of(pid), []).append(pid)
        groups = [(c, ids) for c, ids in by_cell.items() if any(gate.get(i, False) for i in ids)]
        groups.append(("glare, all three", [i for c in GLARE_CELLS for i in by_cell.get(c, [])]))
        for cell, ids in groups:
            base, other, fixed, broken, p = paired({i: today[i] for i in ids}, {i: new[i] for i in ids})
            rows.append(
                {
                    "tuned_on": tune,
                    "reported_on": report,
                    "pick star/xfeat/snn": "none" if chosen is None else "/".join(f"{v:g}" for v in chosen),
                    "cell": cell,
                    "n": len(ids),
                    "gated": sum(gate.get(i, False) for i in ids),
                    "fuse_failures": int(sum(base)),
                    "pick_failures": int(sum(other)),
                    "fixed": fixed,
                    "broken": broken,
                    "p_better": p,
                }
            )
    for row in rows:
        print(row)
    finish("glare-weights", {"rows": rows}, args.json, started)


def add_gates_parser(sub: Any) -> None:
    """The ``gates`` subcommand's arguments (this screen's and veiled_head's)."""
    g = sub.add_parser("gates")
    g.add_argument("dataset")
    g.add_argument("--protocol")
    g.add_argument("--floor", type=float, required=True)
    g.add_argument("--json", required=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    add_gates_parser(sub)
    m = sub.add_parser("members")
    m.add_argument("dataset")
    m.add_argument("--protocol")
    m.add_argument("--gates", nargs="+", default=[])
    m.add_argument("--out", type=Path, required=True)
    m.add_argument("--mimic", action="store_true", help="the XFeat pair re-toned under glare, as the default fuse")
    s = sub.add_parser("screen")
    s.add_argument("--suffix", default="", help="read the stores RUNS/mem-<set><suffix> (screen 2: -mimic)")
    s.add_argument("--json")
    args = parser.parse_args()
    {"gates": gates, "members": members, "screen": screen}[args.cmd](args)


if __name__ == "__main__":
    main()
