#!/usr/bin/env bash
# The grid runs of benchmarks/mimic_lodo.py (screen 2): the three members with +mimic at both sets' floors on both
# sets, then the fused candidate the rule names for each set. Resumable (re-running resumes the run folders).
set -euo pipefail
cd "$(dirname "$0")/.."
B=${B:-/work/runs/robustness-full} M=${M:-/work/runs/mimic/grid2}
MICHIGAN=(../shared/data/michigan --protocol all-pairs) STROMOVKA=(../shared/data/stromovka)
members=()
for floor in 0.005 0.004; do
    for m in grief-star-brief grief-xfeat:scale=0.5 snn-xfeat; do members+=(-m "$m+mimic:floor=$floor"); done
done
run() { tralign robustness run --threads 1 --jobs 2 -q --no-summary -o "$M" "$@"; }
run "${STROMOVKA[@]}" "${members[@]}"
run "${MICHIGAN[@]}" "${members[@]}"
python benchmarks/mimic_lodo.py michigan="$B/michigan,$M/michigan" stromovka="$B/stromovka,$M/stromovka" --fused-specs |
    while read -r name spec; do
        if [ "$name" = michigan ]; then run "${MICHIGAN[@]}" -m "$spec"; else run "${STROMOVKA[@]}" -m "$spec"; fi
    done
