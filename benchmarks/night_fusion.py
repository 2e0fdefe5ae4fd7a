"""Fuse stored member estimates (from ``night_members.py``) under several rules, offline.

    python benchmarks/night_fusion.py /work/runs/members-strom --members "grief-star-brief|grief-xfeat:scale=0.5|snn-xfeat" \
        --rule equal --rule peak

prints the failure rate of each rule in each condition folder that holds every member.
"""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from tralign.methods.fusion import FusedAligner
from tralign.types import Estimate

THRESHOLD = 35.0


def slug(spec: str) -> str:
    import hashlib

    return hashlib.sha1(spec.encode()).hexdigest()[:10]


def to_estimate(row: dict[str, Any]) -> Estimate:
    info: dict[str, Any] = {}
    if "dx" in row:
        info["dx"] = np.asarray(row["dx"], np.float64)
        info["vote_weights"] = None if row.get("vote_weights") is None else np.asarray(row["vote_weights"], np.float64)
    elif "curve" in row:
        info["peak_curve"] = row["curve"]
    if row.get("shift") is None:
        reason = row.get("reason") or "no estimate"
        if row.get("evidence_only"):  # fuse sums its evidence all the same: dropping it changed fused answers
            return Estimate.evidence_only(reason, row["evidence_confidence"], info=info, n_matches=row.get("n_matches", 0))
        return Estimate.none(reason)
    return Estimate(
        shift=row["shift"],
        confidence=row.get("confidence"),
        info=info,
        n_matches=row.get("n_matches", 0),
        n_inliers=row.get("n_inliers", 0),
    )


_LOADED: dict[Path, dict[str, Any]] = {}  # a member's stored rows, read once per process
_ESTIMATES: dict[int, tuple[dict[str, Any], Estimate]] = {}  # id(stored row) -> (the row, its Estimate)
_EVIDENCE: dict[tuple[Any, ...], tuple[Estimate, Any]] = {}  # a member's evidence depends on the estimate and the bins only


def load_members(folder: Path, specs: list[str]) -> list[dict[str, Any]] | None:
    out = []
    for spec in specs:
        path = folder / f"{slug(spec)}.pkl"
        if path not in _LOADED:
            if not path.exists():
                return None
            _LOADED[path] = pickle.loads(path.read_bytes())["rows"]
        out.append(_LOADED[path])
    return out


def estimate_of(row: dict[str, Any]) -> Estimate:
    # keyed by id() for speed; the row is kept beside its estimate so that its id cannot be reused by
    # another (a throw-away dict's id is, once it is collected: it then read a stale estimate)
    cached = _ESTIMATES.get(id(row))
    if cached is None or cached[0] is not row:
        cached = _ESTIMATES[id(row)] = (row, to_estimate(row))
    return cached[1]


class MemoFusion(FusedAligner):
    """``FusedAligner`` whose members' evidence is computed once per stored estimate and reused by
    every candidate with the same bins (the evidence is a pure function of both); same results."""

    def _evidence(self, est: Estimate) -> Any:
        key = (id(est), self.bin_width, self.vote_range, self.inlier_radius, self._edges.shape)
        cached = _EVIDENCE.get(key)
        if cached is None or cached[0] is not est:  # the estimate kept alive with it, as in estimate_of
            cached = _EVIDENCE[key] = (est, super()._evidence(est))
        return cached[1]


def fuse_all(fused: FusedAligner, members: list[dict[str, Any]], weight_fn: Any = None) -> dict[str, tuple[float | None, float]]:
    """pair id -> (fused shift, gt)."""
    out = {}
    static = fused.weights.copy()
    for pid in members[0]:
        rows = [m[pid] for m in members]
        ests = [estimate_of(r) for r in rows]
        if weight_fn is not None:
            fused.weights = np.asarray(weight_fn(ests), np.float64)
            if fused.weights.sum() <= 0:
                fused.weights = static.copy()
        e = fused.fuse(ests)
        fused.weights = static
        out[pid] = (e.shift, rows[0]["gt"], e.confidence)
    return out


def fail(result: dict[str, Any]) -> float:
    from common import is_failure

    f = [is_failure(s, g, THRESHOLD) for s, g, _ in result.values()]
    return 100.0 * float(np.mean(f))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("root", type=Path)
    parser.add_argument("--members", required=True)
    parser.add_argument("--weights", action="append", default=[])
    parser.add_argument("--normalise", default="share")
    args = parser.parse_args()
    specs = args.members.split("|")
    for folder in sorted(p for p in args.root.iterdir() if p.is_dir()):
        members = load_members(folder, specs)
        if members is None:
            continue
        line = [f"{folder.name:>16}"]
        for w in args.weights or ["|".join(["1"] * len(specs))]:
            fused = MemoFusion(members=args.members, weights=w, normalise=args.normalise)
            line.append(f"w={w}: {fail(fuse_all(fused, members)):5.1f}")
        print("  ".join(line), flush=True)


if __name__ == "__main__":
    main()
