# Michigan, GRIEF's all-pairs protocol (every session pair at each place, 330 pairs), the cheap methods only.
out: runs/michigan-all-pairs
datasets:
  - path: ${TRALIGN_DATA}/michigan
    loader: grief-places
    protocol: all-pairs
methods: [star-brief, phase-correlation, ncc, "snn:model=snn-small-stromovka", snn-xfeat]
