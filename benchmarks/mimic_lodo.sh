#!/usr/bin/env bash
# The grid runs of benchmarks/mimic_lodo.py (screen 2): the three members with +mimic at both sets' floors on both
# sets, then the fused candidate the rule names for each set. Resumable (re-running resumes the run folders).
set -euo pipefail
# It takes no arguments (B and M in the environment): --help must not start the grid runs.
case "$#:${1:-}" in
    0:) ;;
    *:-h | *:--help) sed -n '2,3s/^# \{0,1\}//p' "$0"; echo "usage: [B=DIR] [M=DIR] benchmarks/mimic_lodo.sh"; exit 0 ;;
    *) echo "usage: [B=DIR] [M=DIR] benchmarks/mimic_lodo.sh  (no options)" >&2; exit 2 ;;
esac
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
