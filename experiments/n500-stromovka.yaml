# Stromovka, season_00 (summer, map) against season_01 (winter, live): 101 pairs, N = 500 features.
# The docs' "choose a method" and Stromovka result tables are generated from its summary
# (docs/results/n500-stromovka.json). Run: tralign run experiments/n500-stromovka.yaml
out: runs/n500-stromovka
datasets:
  - path: ${TRALIGN_DATA}/stromovka
    loader: grief-seasons
    protocol: reference
methods: [sift, orb, akaze, star-brief, agast-brief, bearnav, phase-correlation, ncc, snn, snn-xfeat]
