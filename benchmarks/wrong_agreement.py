"""Do `fuse`'s members agree on wrong answers because two of them share XFeat's features? (issue 21)

docs/night.md ("A learned arbiter among six answers") found that at night a wrong answer often has more of the other
answers beside it than a right one, and guessed that the XFeat votes and the Siamese curve, which read the same XFeat
features, err together. This counts it pair by pair from the stored members (``lighterglue_fuse.py members``, each as
``fuse`` runs it): for each two members, the pairs on which both are wrong (``|error| > 35 px`` or no estimate) and,
of those, the ones where both answered within 35 px of each other. If sharing features made errors agree, the XFeat
pair would agree far more often than either XFeat member with STAR/BRIEF. Beside it, the agreement expected by chance:
the same two members' answers with one member's shuffled among those pairs (mean of 1,000 shuffles, seed 0; only pairs
where both answered). The truth only counts; nothing is chosen.

    python benchmarks/wrong_agreement.py michigan=/work/runs/lgfuse/mich stromovka=/work/runs/lgfuse/strom \\
        --json docs/results/wrong-agreement.json
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import finish, is_failure, machine, named_folders
from lighterglue_fuse import SNN, STAR, XFEAT, load_stored

THRESHOLD = 35.0
CONDITIONS = ("clean", "night-0.9")
MEMBERS = {STAR: "STAR/BRIEF", XFEAT: "XFeat votes", SNN: "Siamese (XFeat features)"}


def agreement(rows: dict[str, dict[str, Any]], a: str, b: str) -> dict[str, Any]:
    """Pairs both members get wrong, of those the ones where both answered within THRESHOLD of each other, and that
    share with ``b``'s answers shuffled among the pairs where both answered."""
    both = [p for p in rows[a] if is_failure(rows[a][p]["shift"], rows[a][p]["gt"], THRESHOLD)]
    both = [p for p in both if is_failure(rows[b][p]["shift"], rows[b][p]["gt"], THRESHOLD)]
    answered = [p for p in both if rows[a][p]["shift"] is not None and rows[b][p]["shift"] is not None]
    # two answers agree when one, taken as the other's truth, is no failure
    agree = [p for p in answered if not is_failure(rows[a][p]["shift"], rows[b][p]["shift"], THRESHOLD)]
    chance = None
    if len(answered) > 1:
        x = np.array([rows[a][p]["shift"] for p in answered])
        y = np.array([rows[b][p]["shift"] for p in answered])
        rng = np.random.default_rng(0)
        chance = float(np.mean([np.mean(np.abs(x - rng.permutation(y)) <= THRESHOLD) for _ in range(1000)]))
    return {
        "both wrong": len(both),
        "agreeing (within 35 px)": len(agree),
        "both answered": len(answered),
        "chance share (shuffled)": chance,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs="+", help="NAME=FOLDER of lighterglue_fuse.py members")
    parser.add_argument("--json")
    args = parser.parse_args()
    started = machine()
    out = []
    for name, folder in named_folders(args.sets).items():
        for cond in CONDITIONS:
            rows = load_stored(folder / cond / "members.pkl", "lighterglue_fuse.py")["rows"]
            for a, b in itertools.combinations(MEMBERS, 2):
                counts = agreement(rows, a, b)
                answered = counts["both answered"]
                share = counts["agreeing (within 35 px)"] / answered if answered else None
                out.append(
                    {
                        "dataset": name,
                        "condition": cond,
                        "members": f"{MEMBERS[a]} + {MEMBERS[b]}",
                        "share XFeat features": a != STAR and b != STAR,
                        "pairs": len(rows[a]),
                        **counts,
                        "share agreeing": share,
                    }
                )
                print(out[-1], flush=True)
    finish("wrong-agreement", {"rows": out}, args.json, started)


if __name__ == "__main__":
    main()
