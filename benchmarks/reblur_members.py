"""Each member with and without ``+reblur`` on the same pairs, in one pass, kept for offline rules and fusion
(docs/reblur.md).

    python benchmarks/reblur_members.py ../shared/data/stromovka --condition motion-blur:0.9 --condition clean \
        -m grief-star-brief --min-length 5 --out /work/runs/reblur/mem-strom

For every pair of each condition (``clean`` = the real pairs; ``NAME:SEVERITY`` a synthetic one, seed 0 as
in the robustness grid) and every member ``M``: both images are prepared once by ``M+reblur:min_length=L``
(which prepares each image with ``M`` itself), then the pair is compared twice, interleaved: by ``M``
(``M.compare`` of the plain preparations: the plain member) and by ``M+reblur`` (its own ``compare``,
which re-prepares the blurred image when the gate opens). Both are stored as ``night_members.py`` stores
estimates (``OUT/<condition>/<slug(spec)>.pkl``, so ``night_fusion.py`` fuses them), the ``+reblur`` rows
with the side and length of the blur. A larger ``min_length`` is derived offline: a pair whose length is
below it takes the plain row (``+reblur`` is then the plain member's compare, bit for bit).

Times (ms, one thread): ``prep_ms`` the member's own preparation of both images, ``extra_prep_ms`` what
``+reblur`` adds to it (the reduced copy and its anisotropy), ``compare_ms`` the plain compare,
``reblur_compare_ms`` the ``+reblur`` compare (estimate + blur + second preparation + compare).
"""

from __future__ import annotations

import argparse
import json
import pickle
import time
from pathlib import Path
from typing import Any

import numpy as np
from night_members import Images, compact, slug

from tralign.datasets import open_dataset
from tralign.datasets.conditions import with_condition
from tralign.evaluation.executors import set_up_evaluation_process
from tralign.methods import make_method
from tralign.methods.reblur import ReblurPrepared, anisotropy, reduced_linear

THRESHOLD = 35.0


def reblur_spec(member: str, min_length: float) -> str:
    return f"{member}+reblur:min_length={min_length:g}"


def run_member(member: str, min_length: float, pairs: list[Any], images: Images) -> tuple[dict[str, Any], dict[str, Any]]:
    aligner = make_method(reblur_spec(member, min_length))
    prepared: dict[str, ReblurPrepared] = {}
    ms: dict[str, tuple[float, float]] = {}

    def prep(ref: Any) -> ReblurPrepared:
        if ref.key not in prepared:
            img = images.get(ref, aligner.color)
            start = time.perf_counter()
            inner = aligner.inner.prepare(img)
            mid = time.perf_counter()
            small = reduced_linear(img)
            prepared[ref.key] = ReblurPrepared(inner, img, small, anisotropy(small))
            ms[ref.key] = ((mid - start) * 1000, (time.perf_counter() - mid) * 1000)
        return prepared[ref.key]

    plain, reblur = {}, {}
    for pair in pairs:
        a, b = prep(pair.map_image), prep(pair.live_image)
        t0 = time.perf_counter()
        est_plain = aligner.inner.compare(a.inner, b.inner)
        t1 = time.perf_counter()
        est_reblur = aligner.compare(a, b)
        t2 = time.perf_counter()
        prep_ms = ms[pair.map_image.key][0] + ms[pair.live_image.key][0]
        extra_ms = ms[pair.map_image.key][1] + ms[pair.live_image.key][1]
        row = compact(est_plain)
        row.update(gt=pair.gt_shift, ms=prep_ms + (t1 - t0) * 1000, prep_ms=prep_ms, compare_ms=(t1 - t0) * 1000)
        plain[pair.id] = row
        rrow = compact(est_reblur)
        rrow.update(
            gt=pair.gt_shift,
            ms=prep_ms + extra_ms + (t2 - t1) * 1000,
            prep_ms=prep_ms,
            extra_prep_ms=extra_ms,
            reblur_compare_ms=(t2 - t1) * 1000,
            **{f"reblur_{k}": v for k, v in est_reblur.info["reblur"].items()},
        )
        reblur[pair.id] = rrow
    return {"spec": member, "rows": plain}, {"spec": reblur_spec(member, min_length), "rows": reblur}


def fail_rate(rows: dict[str, Any]) -> float:
    from common import is_failure

    return 100.0 * float(np.mean([is_failure(r["shift"], r["gt"], THRESHOLD) for r in rows.values()]))


def save(path: Path, result: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_bytes(pickle.dumps(result))
    tmp.replace(path)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--protocol", default=None)
    parser.add_argument("--condition", action="append", default=[], help="clean or NAME:SEVERITY")
    parser.add_argument("-m", "--member", action="append", default=[])
    parser.add_argument("--min-length", type=float, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--pairs", type=Path, default=None, help="JSON list of clean pair ids: only those (and their renditions)")
    args = parser.parse_args()
    set_up_evaluation_process(1)
    base = open_dataset(args.dataset, **({"protocol": args.protocol} if args.protocol else {}))
    wanted = set(json.loads(args.pairs.read_text())) if args.pairs else None
    for cond in args.condition or ["clean"]:
        name, _, sev = cond.partition(":")
        ds = base if name == "clean" else with_condition(base, name, severity=float(sev))
        pairs = [p for p in ds.pairs if p.gt_shift is not None and (wanted is None or p.id.split("@")[0] in wanted)]
        folder = args.out / (name if name == "clean" else f"{name}-{float(sev):g}")
        folder.mkdir(parents=True, exist_ok=True)
        images = Images()
        for member in args.member:
            p_plain, p_reblur = folder / f"{slug(member)}.pkl", folder / f"{slug(reblur_spec(member, args.min_length))}.pkl"
            if not (p_plain.exists() and p_reblur.exists()):
                start = time.time()
                plain, reblur = run_member(member, args.min_length, pairs, images)
                plain["seconds"] = reblur["seconds"] = time.time() - start
                save(p_plain, plain)
                save(p_reblur, reblur)
            plain, reblur = (pickle.loads(p.read_bytes())["rows"] for p in (p_plain, p_reblur))
            acted = sum(r["reblur_side"] is not None for r in reblur.values())
            extra = np.median([r["reblur_compare_ms"] - plain[k]["compare_ms"] + r["extra_prep_ms"] for k, r in reblur.items()])
            print(
                f"{folder.name:>16} {member:<24} n={len(plain)} plain {fail_rate(plain):5.1f} %"
                f" +reblur {fail_rate(reblur):5.1f} % acted {acted} extra {extra:6.0f} ms/pair (median)",
                flush=True,
            )


if __name__ == "__main__":
    main()
