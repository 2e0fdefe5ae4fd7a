"""Member weights for dark live images, fitted on one set and reported on the other (issue 21).

``fuse`` weighs its three members equally by day and by night. At night 0.9 ``grief-star-brief``
fails on 75 of Michigan's 330 pairs and 42 of Stromovka's 101, against 27 / 27 for
``grief-xfeat:scale=0.5`` (docs/results/night-headroom.json), so a fusion that gives dark images
their own weights might lose fewer pairs there. The dark images would be told apart by the
dark share of ``+darkscale`` (docs/night.md), which separates every clean from every night-0.9
image of Michigan; by day ``fuse`` would stay as it is. This screen asks whether such weights
carry over from one set to the other, before any of it is built into ``fuse``.

The rule, written and committed before any fused result of these weights was computed (the
members' own night rates, today's ``fuse`` and the oracle counts of night_headroom.py had been
seen):

* candidates: weights ``(w_star, w_xfeat, w_snn)`` in {0, 0.5, 1, 2}^3, not all 0 (63, equal
  weights among them), everything else today's ``fuse`` (``share`` normalisation, fixed weights),
  fused offline from the stored member estimates of the night-0.9 pairs;
* on the tuning set, the fewest night-0.9 failures wins; ties: the smallest L1 distance of the
  weights normalised to sum 3 from (1, 1, 1), then the order of the grid. It must fail strictly less
  often than equal weights on the tuning set, else the set picks nothing;
* each pick is reported on the other set's night-0.9 pairs against today's ``fuse``: failures,
  pairs fixed / broken, one-sided exact McNemar p (H1: the pick fails less often);
* it becomes a candidate for ``fuse`` (then built with the dark-share gate and re-measured on
  every condition) only if neither direction's pick fails more often on the set it is reported
  on and at least one has p < 0.05.

    python benchmarks/night_weights.py michigan=/work/runs/cheapfuse/mem-mich stromovka=/work/runs/cheapfuse/mem-strom \
        --json docs/results/night-weights.json
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cheap_fuse import THRESHOLD, load
from multiscale_fuse import TODAY, paired

KEYS = ("star-n1600", "xfeat-s0.5-n1600", "snn-xfeat-s0.5")  # today's members as fuse runs them
GRID = [w for w in itertools.product((0.0, 0.5, 1.0, 2.0), repeat=3) if sum(w) > 0]
CONDITION = "night-0.9"


def failures(folder: Path, condition: str = CONDITION) -> dict[tuple[float, ...], dict[str, bool]]:
    """weights -> pair id -> failed, for every candidate, from the stored members of one set's ``condition``."""
    from common import is_failure
    from night_fusion import MemoFusion, fuse_all

    stored = [load(folder / condition / f"{key}.pkl") for key in KEYS]
    fused = MemoFusion(members=TODAY)
    out = {}
    for w in GRID:
        fused.weights = np.asarray(w, np.float64)
        result = fuse_all(fused, stored)
        out[w] = {pid: is_failure(s, g, THRESHOLD) for pid, (s, g, _) in result.items()}
    return out


def distance_from_equal(w: tuple[float, ...]) -> float:
    scaled = np.asarray(w) * 3 / sum(w)
    return float(np.abs(scaled - 1).sum())


def pick(flags: dict[tuple[float, ...], dict[str, bool]]) -> tuple[float, ...] | None:
    """The rule: see the module docstring; None when nothing beats equal weights on the tuning set."""
    count = {w: sum(f.values()) for w, f in flags.items()}
    best = min(GRID, key=lambda w: (count[w], distance_from_equal(w), GRID.index(w)))
    return best if count[best] < count[(1.0, 1.0, 1.0)] else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=FOLDER of stored members (FOLDER/night-0.9)")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine, named_folders

    started = machine()
    roots = named_folders(args.sets)
    flags = {name: failures(Path(folder)) for name, folder in roots.items()}
    rows = []
    for tune, report in itertools.permutations(flags):
        chosen = pick(flags[tune])
        equal = flags[report][(1.0, 1.0, 1.0)]
        base, other, fixed, broken, p = paired(equal, equal if chosen is None else flags[report][chosen])
        tuned_count = sum(flags[tune][chosen or (1.0, 1.0, 1.0)].values())
        rows.append(
            {
                "tuned_on": tune,
                "reported_on": report,
                "pick star/xfeat/snn": "none" if chosen is None else "/".join(f"{v:g}" for v in chosen),
                "tuning failures pick/equal": f"{tuned_count} / {sum(flags[tune][(1.0, 1.0, 1.0)].values())}",
                "n": len(base),
                "fail_pct_fuse": 100.0 * float(np.mean(base)),
                "fail_pct_pick": 100.0 * float(np.mean(other)),
                "fixed": fixed,
                "broken": broken,
                "p_better": p,
            }
        )
    for row in rows:
        print(row)
    finish("night-weights", {"rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
