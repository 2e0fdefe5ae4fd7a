# Stromovka, season_00 (summer, map) against season_01 (winter, live): 101 pairs, N = 500 features.
# docs/results.md's Stromovka table (and the example in docs/development.md) is generated from its summary
# (docs/results/n500-stromovka.json). The README's "Choose a method" table is not: it comes from the fusion
# runs of docs/fusion-confidence.md (docs/results/fusion-*.json). Run: tralign run experiments/n500-stromovka.yaml
out: runs/n500-stromovka
datasets:
  - path: ${TRALIGN_DATA}/stromovka
    loader: grief-seasons
    protocol: reference
methods: [sift, orb, akaze, star-brief, agast-brief, bearnav, phase-correlation, ncc, snn, snn-xfeat]
