"""How much a better fusion of today's members could buy at night, and how much needs better members (issue 21).

For each data set and condition (clean, night 0.9), from the member estimates stored by
``benchmarks/cheap_fuse.py`` / ``multiscale_fuse.py`` (each member as ``fuse`` runs it, on every
pair): ``fuse``'s failures (the stored members fused offline by ``FusedAligner.fuse``, the
same answers as ``tralign evaluate -m fuse``), each member's, and the *oracle* counts — the pairs
on which none of the three members' answers is within 35 px of the truth (no rule that picks one
member's answer can get them right), and the same over every stored variant (grief-xfeat at
scales 0.5-0.25 and 1,600 / 1,000 / 800 keypoints, grief-star-brief at 1,600 / 1,200 / 800,
snn-xfeat at 0.5 / 0.4). Issue 21's night goal is at most twice the clean failures, so a rule
among today's members can reach it only if the oracle count is within that bound. The truth is
used only to count, after the fact; nothing here chooses a parameter.

    python benchmarks/night_headroom.py michigan=/work/runs/cheapfuse/mem-mich stromovka=/work/runs/cheapfuse/mem-strom \
        --json docs/results/night-headroom.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cheap_fuse import CONDITIONS, THRESHOLD, load
from multiscale_fuse import fused_failures

MEMBERS = {"grief-star-brief": "star-n1600", "grief-xfeat:scale=0.5": "xfeat-s0.5-n1600", "snn-xfeat": "snn-xfeat-s0.5"}


def wrong(rows: dict, ids: list[str]) -> np.ndarray:
    from common import is_failure

    return np.array([is_failure(rows[i]["shift"], rows[i]["gt"], THRESHOLD) for i in ids])


def rows_for(name: str, folder: Path) -> list[dict]:
    out = []
    clean_fuse = None
    for cond in CONDITIONS:
        fused = fused_failures(folder / cond, None)
        ids = sorted(fused)
        fuse_wrong = np.array([fused[i] for i in ids])
        members = {spec: wrong(load(folder / cond / f"{key}.pkl"), ids) for spec, key in MEMBERS.items()}
        variants = sorted(p.stem for p in (folder / cond).glob("*.pkl"))
        every = [wrong(load(folder / cond / f"{v}.pkl"), ids) for v in variants]
        none_of_three = np.all(list(members.values()), axis=0)
        none_of_all = np.all(every, axis=0)
        if cond == "clean":
            clean_fuse = int(fuse_wrong.sum())
        out.append(
            {
                "dataset": name,
                "condition": cond,
                "pairs": len(ids),
                "fuse_failures": int(fuse_wrong.sum()),
                **{f"{spec} failures": int(w.sum()) for spec, w in members.items()},
                "no member right (3)": int(none_of_three.sum()),
                "fuse wrong where a member is right": int((fuse_wrong & ~none_of_three).sum()),
                "fuse right where no member is": int((~fuse_wrong & none_of_three).sum()),
                "stored variants": len(variants),
                "no variant right": int(none_of_all.sum()),
                "goal: at most": "-" if cond == "clean" else 2 * int(clean_fuse or 0),
            }
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", help="NAME=FOLDER of stored members (FOLDER/clean, FOLDER/night-0.9)")
    parser.add_argument("--json")
    args = parser.parse_args()
    from common import finish, machine

    started = machine()
    rows = [row for item in args.sets for row in rows_for(*_split(item))]
    for row in rows:
        print(row)
    finish("night-headroom", {"rows": rows}, args.json, started)


def _split(item: str) -> tuple[str, Path]:
    from common import named_folders

    return next(iter(named_folders([item]).items()))


if __name__ == "__main__":
    main()
