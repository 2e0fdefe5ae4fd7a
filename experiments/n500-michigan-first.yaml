# Michigan, first-session protocol: sessions 02-12 against session 01 at each of the 5 places (55 pairs), N = 500.
# `snn` is trained on Michigan, so the Stromovka-trained model stands in for it here (never test on the training set).
out: runs/n500-michigan-first
datasets:
  - path: ${TRALIGN_DATA}/michigan
    loader: grief-places
    protocol: first-session
methods: [sift, orb, akaze, star-brief, agast-brief, bearnav, phase-correlation, ncc, "snn:model=snn-small-stromovka", snn-xfeat]
