"""Leave-one-data-set-out: the XFeat Siamese heads with and without synthetic-condition augmentation.

Reads the member estimates that ``night_members.py`` stored (``ROOT/<condition>/<slug>.pkl``) of
``snn-xfeat`` (untrained head), ``snn-xfeat-<T>`` (trained on T) and ``snn-xfeat-<T>-aug`` (trained
on T with ``--condition-augment``) on the OTHER set, and writes per reported set

* ``OUT-<T>-to-<R>.json``: fail % of each head per condition with a 95 % Wilson interval;
* ``OUT-paired-<T>-to-<R>.json``: the paired comparisons (augmented vs untrained, augmented vs
  trained, trained vs untrained): 95 % paired-bootstrap interval of the difference, fixed /
  broken pairs and the one-sided exact McNemar p (H1: the second fails less), as in night_lodo.py;
* with ``--fuse``, ``OUT-fuse-<T>-to-<R>.json``: today's ``fuse`` against the same fusion with the
  augmented head as its Siamese member, fused offline from the stored members exactly as
  ``tralign evaluate`` fuses them (``FusedAligner.fuse``).

With ``--variant night`` the three heads are ``snn-xfeat``, ``snn-xfeat-<T>-aug`` and the
night-only augmented ``snn-xfeat-<T>-night`` (the last compared with the first two), and night at
severities 0.3 and 0.6 is reported where stored (``ROOT/night-0.3``, ``ROOT/night-0.6``).

    python benchmarks/night_heads.py michigan:stromovka=/work/runs/nighthead/mem-strom \
        stromovka:michigan=/work/runs/nighthead/mem-mich --out docs/results/night-heads --fuse
    python benchmarks/night_heads.py michigan:stromovka=/work/runs/nightaug/mem-strom \
        stromovka:michigan=/work/runs/nightaug/mem-mich --variant night --out docs/results/night-heads-night
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from common import named_folders
from night_fusion import load_members
from night_lodo import compare, failures, write
from night_select import BASE, CONDITIONS


def wilson(k: int, n: int) -> str:
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return f"{100 * k / n:.1f} [{100 * ci.low:.1f}, {100 * ci.high:.1f}]"


# night at the grid's lower severities after clean (only where stored; the -aug heads' roots have none)
ALL_CONDITIONS = (CONDITIONS[0], "night-0.3", "night-0.6", *CONDITIONS[1:])
NAMES = {"aug": "the augmented head", "night": "the night-augmented head"}


def heads(trained_on: str, variant: str = "aug") -> tuple[str, str, str]:
    """(baseline, second baseline, head): the untrained head, the one trained without (or with all-condition)
    augmentation, and the augmented (or night-only augmented) one."""
    if variant == "night":
        return "snn-xfeat", f"snn-xfeat-{trained_on}-aug", f"snn-xfeat-{trained_on}-night"
    return "snn-xfeat", f"snn-xfeat-{trained_on}", f"snn-xfeat-{trained_on}-aug"


def present(root: Path, specs: list[str]) -> list[str]:
    return [c for c in ALL_CONDITIONS if load_members(root / c, specs) is not None]


def rates(root: Path, trained_on: str, variant: str = "aug") -> list[dict[str, Any]]:
    specs = list(heads(trained_on, variant))
    rows = []
    for cond in present(root, specs):
        fails = {spec: failures(root, cond, [spec], None) for spec in specs}
        ids = set.intersection(*(set(f) for f in fails.values()))
        row: dict[str, Any] = {"condition": cond, "n": len(ids)}
        for spec in specs:
            row[f"{spec} fail % (95 % CI)"] = wilson(sum(fails[spec][i] for i in ids), len(ids))
        rows.append(row)
    return rows


def paired(root: Path, trained_on: str, variant: str = "aug") -> list[dict[str, Any]]:
    untrained, trained, aug = heads(trained_on, variant)
    rows = []
    for base, other in ((untrained, aug), (trained, aug), (untrained, trained)):
        for cond in present(root, [base, other]):
            a, b = failures(root, cond, [base], None), failures(root, cond, [other], None)
            ids = sorted(set(a) & set(b))
            result = compare({i: a[i] for i in ids}, {i: b[i] for i in ids}, ("baseline", "head"))
            rows.append({"head": other, "baseline": base, "condition": cond, **result})
    return rows


def fused(root: Path, trained_on: str, variant: str = "aug") -> list[dict[str, Any]]:
    members = [*BASE[:2], heads(trained_on, variant)[2]]
    rows = []
    for cond in present(root, [*BASE, members[2]]):
        today = failures(root, cond, list(BASE), "fixed")
        other = failures(root, cond, members, "fixed")
        spec = "fuse:members=" + "|".join(members)
        rows.append({"condition": cond, "fusion": spec, **compare(today, other, ("fuse", f"with {NAMES[variant]}"))})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("sets", nargs="+", help="TRAINED:REPORTED=ROOT of night_members.py output")
    parser.add_argument("--out", required=True, help="file stem")
    parser.add_argument("--fuse", action="store_true", help="also the fusion with the augmented head as its Siamese member")
    parser.add_argument("--variant", choices=sorted(NAMES), default="aug", help="aug: the -aug heads; night: the -night heads")
    args = parser.parse_args()
    for names, root in named_folders(args.sets).items():
        trained_on, reported = names.split(":")
        extra = {"trained_on": trained_on, "reported_on": reported, "threshold_px": 35.0}
        for kind, fn in (("", rates), ("paired-", paired), *((("fuse-", fused),) if args.fuse else ())):
            rows = fn(Path(root), trained_on, args.variant)
            write(f"{args.out}-{kind}{trained_on}-to-{reported}.json", rows, extra)
            for row in rows:
                print(trained_on, "->", reported, row, flush=True)


if __name__ == "__main__":
    main()
