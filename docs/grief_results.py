"""Summaries of a GRIEF run folder split into real pairs and synthetic-condition pairs.

Usage: python docs/grief_results.py RUN OUT_PREFIX [BASELINE METHOD]

``tralign summary RUN --by condition`` puts Michigan's real pairs in one group per session
(the grief-places loader's condition), so this writes OUT_PREFIX-clean.json (pairs without
the ``synthetic`` tag) and OUT_PREFIX-night.json (with it), each in ``tralign summary
--format json``'s layout, using tralign's own ``summarize``. With BASELINE and METHOD it also
writes OUT_PREFIX-compare.json: ``tralign compare``'s one-sided Wilcoxon test (method's errors
smaller) on all pairs, the real pairs and the synthetic ones.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from tralign.evaluation.metrics import summarize
from tralign.evaluation.runner import load_results
from tralign.reporting.summary import format_summary
from tralign.reporting.tables import clean_value


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a GRIEF run folder")
    parser.add_argument("prefix", metavar="OUT_PREFIX")
    parser.add_argument("baseline", nargs="?", metavar="BASELINE", help="with METHOD: also write OUT_PREFIX-compare.json")
    parser.add_argument("method", nargs="?", metavar="METHOD")
    args = parser.parse_args(argv)
    if (args.baseline is None) != (args.method is None):
        parser.error("give both BASELINE and METHOD, or neither")
    if not args.run.exists():
        raise SystemExit(f"missing run folder {args.run}: make it with the commands in docs/grief.md")
    prefix = args.prefix
    results = load_results(args.run)
    synthetic = results["tags"].fillna("").astype(str).str.split(";").apply(lambda tags: "synthetic" in tags)
    parts = {"all": results, "clean": results[~synthetic], "night": results[synthetic]}
    for name in ("clean", "night"):
        table = summarize(parts[name])
        with open(f"{prefix}-{name}.json", "w") as fh:
            fh.write(format_summary(table, "json"))
        print(f"## {name}\n" + format_summary(table, "markdown"))
    if args.method:
        from tralign.evaluation import stats

        baseline, method = args.baseline, args.method
        records = []
        for name, part in parts.items():
            for row in stats.compare_methods(part, [baseline], [method]):
                records.append({"pairs": name, **{k: clean_value(v) for k, v in row.as_dict().items()}})
        with open(f"{prefix}-compare.json", "w") as fh:
            json.dump(records, fh, indent=2)
        for r in records:
            print(
                f"{r['pairs']:6s} n={r['n']} median {r['median_baseline']:.1f} -> {r['median_method']:.1f} "
                f"W={r['w']} p={r['p']:.3g} r={r['effect']:.2f}"
            )


if __name__ == "__main__":
    main()
