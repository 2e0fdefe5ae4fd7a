"""The cascade of ``fuse``: its threshold fixed on one data set, its accuracy and cost on the other.

    python benchmarks/fuse_cascade.py --json docs/results/fuse-cascade.json [--stages-cache runs/cascade-stages.json]

For every pair of Michigan (all pairs) and Stromovka, by day and under synthetic night
(``night``, severity 0.9), the default members of ``fuse`` are run once (one thread, the map
and live images prepared as ``fuse`` prepares them), and the fusion after the first stage
(the XFeat members) and after both stages is computed from their estimates, exactly as the
cascade computes them. Also timed (process CPU time): each stage's share of a live frame, the
live image's preparation by that stage's members plus their comparisons and the fusion.

The threshold: a pair is a *loss* when the first stage's answer fails (``|error| > 35 px`` or
no estimate) and the full fusion's does not. On the fitting set (both conditions) a logistic
model of the loss probability against the first stage's confidence is fitted (maximum
likelihood); the threshold is the confidence where that probability falls to ``--risk``
(1/1000, fixed before looking at the results). Each set's threshold is used on the other set
(leave-one-data-set-out). The fitted threshold is the larger of the two, rounded up to two
decimals: a higher threshold stops on a subset of the frames a lower one stops on, so where
the lower one lost no pair, it cannot either. It becomes fuse's default only if each set's
threshold lost no pair on the other set; otherwise the default runs every member
(``default_threshold`` null). Cost per live frame: the first stage's
time, plus the second's on the frames that go on.

``--first snn``: the cheapest member alone first (``snn-xfeat`` on the dense features of XFeat's
network; its stage's cost is the network plus the Siamese member's comparison), then the other
two members (XFeat's keypoint step from the same pass, ``grief-star-brief``). Evaluated from
the members' estimates exactly as the cascade would fuse them; not implemented as an option.

``--first star``: ``grief-star-brief`` alone first (STAR + BRIEF + the Hamming matching, the
cheapest member since the popcount kernel), then the XFeat pair; same rule, same risk, same
leave-one-data-set-out test (fixed before this variant was run). Not implemented as an option.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import DATA, finish, is_failure, machine, pin, table

SETS = ("michigan", "stromovka")
CONDITIONS = ("day", "night")
FAIL_PX = 35.0


def _stage_rows(
    ds: Any, fuse: Any, first: tuple[int, ...], prepare: Any, prepared: dict[str, Any], label: str, evict: bool
) -> list[dict[str, Any]]:
    """Each pair's first-stage and full fusion with the CPU ms of each stage's share of the live frame;
    ``evict`` drops each live image's preparation after its pair (a night rendition is one pair's)."""
    import numpy as np

    from tralign.methods.fuse_stages import SKIPPED
    from tralign.types import Estimate

    members = fuse.members
    rows = []
    for pair in ds.pairs:
        (pm, _), (pl, prep_ms) = prepare(pair.map_image), prepare(pair.live_image)
        start = time.process_time()
        ests = [members[i].compare(pm[i], pl[i]) if i in first else None for i in range(len(members))]
        partial = fuse.fuse([e if e is not None else Estimate.none(SKIPPED) for e in ests])
        t1 = time.process_time()
        ests = [e if e is not None else members[i].compare(pm[i], pl[i]) for i, e in enumerate(ests)]
        full = fuse.fuse(ests)
        t2 = time.process_time()
        rows.append(
            {
                "id": pair.id,
                "gt": pair.gt_shift,
                "stage1": [partial.shift, partial.confidence],
                "full": [full.shift, full.confidence],
                "stage1_ms": prep_ms[0] + (t1 - start) * 1000,
                "stage2_ms": prep_ms[1] + (t2 - t1) * 1000,
            }
        )
        if evict:
            prepared.pop(pair.live_image.key, None)
    print(f"{label}: {len(rows)} pairs, median stage-1 ms {np.median([r['stage1_ms'] for r in rows]):.1f}", flush=True)
    return rows


def stage_data(dataset: str, condition: str) -> list[dict[str, Any]]:
    """Per pair: ground truth, the first stage's and the full fusion's shift and confidence, and
    the CPU ms of each stage's share of the live frame."""

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.methods import make_method

    ds = open_dataset(DATA / dataset)
    if condition == "night":
        ds = with_condition(ds, "night", severity=0.9)
    fuse = make_method("fuse:cascade=none")
    first = fuse.stages[0]
    prepared: dict[str, tuple[Any, list[float]]] = {}

    def prepare(ref: Any) -> tuple[Any, list[float]]:
        if ref.key not in prepared:
            img = ref.load()
            start = time.process_time()
            part = fuse.shared_xfeat.prepare(fuse.members, [img] * len(fuse.members), only=first)
            t1 = time.process_time()
            rest = [fuse.members[i].prepare(img) for i in range(len(fuse.members)) if i not in first]
            t2 = time.process_time()
            it = iter(rest)
            prep = tuple(part[i] if i in first else next(it) for i in range(len(fuse.members)))
            prepared[ref.key] = (prep, [(t1 - start) * 1000, (t2 - t1) * 1000])
        return prepared[ref.key]

    rows = _stage_rows(ds, fuse, first, prepare, prepared, f"{dataset} {condition}", evict=condition == "night")
    return rows


def stage_data_star_first(dataset: str, condition: str) -> list[dict[str, Any]]:
    """As :func:`stage_data`, with ``grief-star-brief`` alone as the first stage and the XFeat pair
    (one shared XFeat pass) second (``--first star``)."""

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.methods import make_method

    ds = open_dataset(DATA / dataset)
    if condition == "night":
        ds = with_condition(ds, "night", severity=0.9)
    fuse = make_method("fuse:cascade=none")
    xfeat_pair = fuse.stages[0]
    first = tuple(i for i in range(len(fuse.members)) if i not in xfeat_pair)
    prepared: dict[str, tuple[Any, list[float]]] = {}

    def prepare(ref: Any) -> tuple[Any, list[float]]:
        if ref.key not in prepared:
            img = ref.load()
            start = time.process_time()
            mine = {i: fuse.members[i].prepare(img) for i in first}
            t1 = time.process_time()
            part = fuse.shared_xfeat.prepare(fuse.members, [img] * len(fuse.members), only=xfeat_pair)
            t2 = time.process_time()
            prep = tuple(mine[i] if i in first else part[i] for i in range(len(fuse.members)))
            prepared[ref.key] = (prep, [(t1 - start) * 1000, (t2 - t1) * 1000])
        return prepared[ref.key]

    fuse.prepare(ds.pairs[0].map_image.load())  # warm-up outside the timing: the network's session, lazy set-up
    rows = _stage_rows(ds, fuse, first, prepare, prepared, f"{dataset} {condition}", evict=condition == "night")
    return rows


def stage_data_snn_first(dataset: str, condition: str) -> list[dict[str, Any]]:
    """As :func:`stage_data`, with ``snn-xfeat`` alone as the first stage (``--first snn``)."""

    from tralign.datasets import open_dataset
    from tralign.datasets.conditions import with_condition
    from tralign.methods import make_method
    from tralign.methods.features.networks import _xfeat

    ds = open_dataset(DATA / dataset)
    if condition == "night":
        ds = with_condition(ds, "night", severity=0.9)
    fuse = make_method("fuse:cascade=none")
    shared, members = fuse.shared_xfeat, fuse.members
    (snn,) = shared.takers
    first = (snn,)
    opts = members[shared.source].options
    spent: dict[str, float] = {}

    def timed(owner: Any, name: str, label: str) -> None:  # process CPU ms of one function, per call
        inner = getattr(owner, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.process_time()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[label] = spent.get(label, 0.0) + (time.process_time() - start) * 1000

        setattr(owner, name, wrapper)

    timed(_xfeat(opts.detection_threshold, opts.runtime).net, "forward", "network")
    timed(members[snn], "prepare_from_xfeat", "snn")
    prepared: dict[str, tuple[Any, list[float]]] = {}

    def prepare(ref: Any) -> tuple[Any, list[float]]:
        if ref.key not in prepared:
            img = ref.load()
            spent.clear()
            start = time.process_time()
            part = shared.prepare(members, [img] * len(members), only=tuple(sorted({shared.source, snn})))
            t1 = time.process_time()
            rest = {i: members[i].prepare(img) for i in range(len(members)) if part[i] is None}
            t2 = time.process_time()
            prep = tuple(part[i] if part[i] is not None else rest[i] for i in range(len(members)))
            mine = spent.get("network", 0.0) + spent.get("snn", 0.0)
            prepared[ref.key] = (prep, [mine, (t1 - start) * 1000 - mine + (t2 - t1) * 1000])
        return prepared[ref.key]

    fuse.prepare(ds.pairs[0].map_image.load())  # warm-up outside the timing: the network's session, lazy set-up
    rows = _stage_rows(ds, fuse, first, prepare, prepared, f"{dataset} {condition}", evict=condition == "night")
    return rows


def failed(answer: list[Any], gt: float) -> bool:
    return is_failure(answer[0], gt, FAIL_PX)


def fit_threshold(rows: list[dict[str, Any]], risk: float) -> dict[str, Any]:
    """Logistic P(loss | first-stage confidence) by Newton's method; the confidence where it is ``risk``."""
    import numpy as np

    scored = [r for r in rows if r["stage1"][0] is not None]
    x = np.array([r["stage1"][1] for r in scored], dtype=np.float64)
    y = np.array([failed(r["stage1"], r["gt"]) and not failed(r["full"], r["gt"]) for r in scored], dtype=np.float64)
    design = np.c_[np.ones_like(x), x]
    w = np.zeros(2)
    for _ in range(100):
        p = 1 / (1 + np.exp(-design @ w))
        step = np.linalg.solve((design * (p * (1 - p))[:, None]).T @ design + 1e-9 * np.eye(2), design.T @ (y - p))
        w += step
        if np.max(np.abs(step)) < 1e-10:
            break
    threshold = (math.log(risk / (1 - risk)) - w[0]) / w[1] if w[1] < 0 else float("inf")
    losses = sorted((float(c) for c, lost in zip(x, y, strict=True) if lost), reverse=True)
    return {"intercept": float(w[0]), "slope": float(w[1]), "threshold": float(threshold), "losses": int(y.sum()),
            "most_confident_loss": losses[0] if losses else None, "pairs": len(rows)}  # fmt: skip


def outcome(rows: list[dict[str, Any]], threshold: float) -> dict[str, Any]:
    import numpy as np

    stop = np.array([r["stage1"][0] is not None and r["stage1"][1] >= threshold for r in rows])
    fail_full = np.array([failed(r["full"], r["gt"]) for r in rows])
    fail_stage = np.array([failed(r["stage1"], r["gt"]) for r in rows])
    fail_cascade = np.where(stop, fail_stage, fail_full)
    s1, s2 = (np.array([r.get(k, np.nan) for r in rows], dtype=np.float64) for k in ("stage1_ms", "stage2_ms"))
    cost = s1 + np.where(stop, 0.0, s2)
    timed = bool(np.isfinite(cost).all())  # stage data from another script may carry no timing
    return {
        "pairs": len(rows),
        "threshold": threshold,
        "stopped_early": float(stop.mean()),
        "fail_rate_fuse": float(fail_full.mean()),
        "fail_rate_cascade": float(fail_cascade.mean()),
        "fail_pct_fuse": float(100 * fail_full.mean()),
        "fail_pct_cascade": float(100 * fail_cascade.mean()),
        "lost": int((stop & fail_stage & ~fail_full).sum()),
        "gained": int((stop & ~fail_stage & fail_full).sum()),
        "ms_fuse": float(np.mean(s1 + s2)) if timed else None,
        "ms_cascade": float(np.mean(cost)) if timed else None,
        "ms_median_fuse": float(np.median(s1 + s2)) if timed else None,
        "ms_median_cascade": float(np.median(cost)) if timed else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--risk", type=float, default=1e-3)
    parser.add_argument("--stages-cache", help="JSON of the per-pair stage data: read if it exists, else written")
    parser.add_argument(
        "--first",
        choices=["xfeat", "snn", "star"],
        default="xfeat",
        help="the first stage: the XFeat pair, snn-xfeat, or grief-star-brief",
    )
    parser.add_argument("--json")
    args = parser.parse_args()
    pin()
    started = machine()
    cache = Path(args.stages_cache) if args.stages_cache else None
    if cache is not None and cache.is_file():
        data = json.loads(cache.read_text())
    else:
        stages = {"xfeat": stage_data, "snn": stage_data_snn_first, "star": stage_data_star_first}[args.first]
        data = {f"{d}/{c}": stages(d, c) for d in SETS for c in CONDITIONS}
        if cache is not None:
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps(data))
    fits = {d: fit_threshold([r for c in CONDITIONS for r in data[f"{d}/{c}"]], args.risk) for d in SETS}
    default = math.ceil(max(f["threshold"] for f in fits.values()) * 100) / 100
    rows = []
    for d in SETS:
        other = next(s for s in SETS if s != d)
        for c in CONDITIONS:
            for rule, threshold in ((f"fitted on {other}", fits[other]["threshold"]), ("larger fit", default)):
                rows.append({"dataset": d, "condition": c, "threshold_from": rule, **outcome(data[f"{d}/{c}"], threshold)})
    columns = ["dataset", "condition", "threshold_from", "threshold", "stopped_early", "fail_pct_fuse", "fail_pct_cascade"]
    columns += ["lost", "gained", "ms_fuse", "ms_cascade"]
    print(table(rows, columns))
    lodo_lost = sum(r["lost"] for r in rows if r["threshold_from"].startswith("fitted on"))
    shipped = default if lodo_lost == 0 else None
    print("fits:", json.dumps(fits), "larger fit:", default)
    print("pairs lost with the other set's threshold:", lodo_lost, "default:", shipped)
    summary = {
        "first": args.first,
        "risk": args.risk,
        "fits": fits,
        "fitted_threshold": default,
        "pairs_lost_leave_one_out": lodo_lost,
    }
    finish("fuse-cascade", {**summary, "default_threshold": shipped, "rows": rows}, args.json, started)


if __name__ == "__main__":
    main()
