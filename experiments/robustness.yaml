# The robustness benchmark: every data set x synthetic condition (night, transition, fog, motion-blur,
# glare, jpeg) x severity 0.3/0.6/0.9, plus the clean pairs, for today's fuse and its members.
# Run: tralign robustness run --config experiments/robustness.yaml  (one resumable run folder per data set:
# runs/robustness/michigan, runs/robustness/stromovka, each with its robustness.json); see docs/robustness.md.
out: runs/robustness
datasets:
  - path: ${TRALIGN_DATA}/michigan
    loader: grief-places
    protocol: all-pairs
  - path: ${TRALIGN_DATA}/stromovka
    loader: grief-seasons
    protocol: reference
methods: [fuse, grief-star-brief, "grief-xfeat:scale=0.5", snn-xfeat, star-brief]
severities: [0.3, 0.6, 0.9]
