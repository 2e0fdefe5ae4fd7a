# The 10 Stromovka pairs shipped inside the package: a one-minute try of the whole pipeline.
out: runs/sample
datasets:
  - path: src/tralign/datasets/sample/stromovka
methods: [star-brief, ncc]
