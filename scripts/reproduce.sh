#!/usr/bin/env bash
# Re-measures the result tables of docs/results.md on the full data sets (TRALIGN_DATA, default ../shared/data).
# First the generated tables (experiments/*.yaml -> docs/results/*.json), then the older hand-kept
# ("measured 2026-12-13") tables, which are still flags rather than experiment files.
# Takes about 30-60 min of one core; results land in runs/ and are resumable (re-run to continue).
set -euo pipefail
# It takes no arguments: --help (or anything else) must not start the runs that rewrite docs/results/*.json.
case "$#:${1:-}" in
    0:) ;;
    *:-h | *:--help) sed -n '2,5s/^# \{0,1\}//p' "$0"; echo "usage: scripts/reproduce.sh  (no options; TRALIGN_DATA picks the data)"; exit 0 ;;
    *) echo "usage: scripts/reproduce.sh  (no options; TRALIGN_DATA picks the data)" >&2; exit 2 ;;
esac
cd "$(dirname "$0")/.."
DATA=${TRALIGN_DATA:-../shared/data}
T=.venv/bin/tralign
export TRALIGN_DATA=$DATA
$T run -q experiments/n500-stromovka.yaml experiments/n500-michigan-first.yaml experiments/michigan-all-pairs.yaml
for r in n500-stromovka n500-michigan-first michigan-all-pairs; do $T summary "runs/$r" --format json > "docs/results/$r.json"; done
.venv/bin/python scripts/docs_tables.py
N500=(sift surf orb kaze akaze brisk star-brief agast-brief beblid teblid bearnav phase-correlation ncc)
args=(); for m in "${N500[@]}"; do args+=(--method "$m"); done
# GRIEF protocol: Michigan, all 330 session pairs, 1600 features, 35 px
$T evaluate "$DATA/michigan" --protocol all-pairs -q --out runs/grief-michigan \
  --method grief-sift --method grief-usift --method grief-surf --method grief-orb --method grief-brisk --method grief-star-brief \
  --method grief-sift:n_features=500 --method grief-usift:n_features=500 --method grief-surf:n_features=500 \
  --method grief-orb:n_features=500 --method grief-brisk:n_features=500 --method grief-star-brief:n_features=500
$T evaluate "$DATA/stromovka" -q --out runs/grief-stromovka \
  --method grief-sift --method grief-usift --method grief-surf --method grief-orb --method grief-brisk --method grief-star-brief \
  --method grief-usift:n_features=500 --method grief-star-brief:n_features=500 --method grief-orb:n_features=500 \
  --method grief-sift:n_features=500 --method grief-surf:n_features=500 --method grief-brisk:n_features=500
# Thesis-like settings (N = 500) on Michigan (both protocols) and Stromovka (season_00 vs season_01, 101 pairs)
$T evaluate "$DATA/michigan" --protocol all-pairs -q --out runs/n500-michigan-all "${args[@]}"
$T evaluate "$DATA/michigan" --protocol first-session -q --out runs/n500-michigan-first "${args[@]}"
$T evaluate "$DATA/stromovka" -q --out runs/n500-stromovka "${args[@]}"
# Why the thesis-like STAR/BRIEF fails more often than GRIEF's protocol at N = 500
$T evaluate "$DATA/michigan" --protocol all-pairs -q --out runs/star-ablation --method star-brief \
  --method star-brief:n_offsets=20 --method star-brief:max_dy=100 --method star-brief:ratio=1.0 \
  --method star-brief:n_offsets=20,max_dy=100 --method star-brief:n_offsets=20,max_dy=100,ratio=1.0
for r in grief-michigan grief-stromovka star-ablation n500-michigan-all n500-michigan-first n500-stromovka; do
  echo "## $r"; $T summary "runs/$r" --format markdown; echo
done
.venv/bin/python scripts/foundation_tables.py runs
$T nav runs/n500-stromovka --format markdown
