"""The floor gate's rule of ``+deglare`` (docs/glare.md): per data set, the largest floor over every clean image
(map and live), rounded up to 0.001.

    python benchmarks/glare_floor.py --json docs/results/glare-floor-rule.json
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from tralign.datasets import open_dataset
from tralign.methods.glare import glare_floor

SETS = (("michigan", "michigan", {"protocol": "all-pairs"}), ("stromovka", "stromovka", {}))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", type=Path, default=Path("../shared/data"))
    parser.add_argument("--json", type=Path, required=True)
    args = parser.parse_args()
    rows = []
    for name, folder, options in SETS:
        ds = open_dataset(args.data / folder, **options)
        refs = {ref.key: ref for pair in ds.pairs for ref in (pair.map_image, pair.live_image)}
        floors = np.array([glare_floor(ref.load(color=False)) for ref in refs.values()])
        rows.append(
            {
                "data set": name,
                "clean images": len(floors),
                "largest floor": round(float(floors.max()), 5),
                "99th percentile": round(float(np.percentile(floors, 99)), 5),
                "floor_rule": math.ceil(float(floors.max()) * 1000) / 1000,
            }
        )
        print(rows[-1], flush=True)
    args.json.write_text(json.dumps({"benchmark": "glare-floor", "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
