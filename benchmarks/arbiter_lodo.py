"""A learned arbiter among six answers per pair, leave-one-data-set-out (issue 21).

Among ``fuse``'s members, ``snn-xfeat:template=both`` and ``ncc`` the night answer is often there
(docs/night.md, "With two methods that are not members"); the hand-made choices among them lost. This
screen learns the choice on one set and applies it to the other. The rule (fixed by the lead and
committed with this script, before any arbiter was fitted or applied; docs/night.md, "A learned arbiter
among six answers"), verbatim:

* Per pair (rendition), six candidate answers: `fuse`'s, each of its three members' (as fuse
  runs them), `snn-xfeat:template=both`'s and `ncc`'s. A candidate with no estimate is not
  selectable; a pair with no selectable candidate is "no estimate".
* Features of a candidate answer c, fixed: the method's one-hot (6), its confidence
  (`Estimate.confidence`, None -> 0), the number of the other five answers within 35 px of c, and
  `fuse`'s confidence on that pair. Standardised with the tuning set's mean/std.
* Model: logistic regression, L2 penalty with C = 1.0 (fixed, not tuned), fitted (numpy/scipy
  only: scipy.optimize.minimize on the penalised log-loss; no sklearn) on the tuning set's clean
  AND night-0.9 renditions, target "c within 35 px of the truth". Per pair the arbiter answers
  the candidate with the highest predicted probability (ties: fuse, then member order).
* Tune on Michigan, report on Stromovka, and the reverse. Report per reported set and condition
  (clean, night 0.9): fail % of fuse and of the arbiter, pairs fixed / broken, one-sided exact
  McNemar p ("fails less often"), and the fitted coefficients.
* The arbiter becomes a default candidate only if on BOTH reported sets its clean failures are
  no more than fuse's and its night failures fewer, and on at least one p < 0.05. A default
  change would still need the full robustness grid and latency (NOT part of this screen; do not
  change any default): report only whether it qualifies.
* Also report, clearly labelled as in-sample and not a result, the arbiter fitted and applied on
  the same set (an upper bound of what the features can do).

How the rule is read here (decided with it, before any fit): the model is fitted on the selectable
candidates only (those with an estimate: the ones the arbiter can answer), and their rows alone give
the mean/std (a feature with std 0 is left unscaled). The penalty is sklearn's convention for C,
``0.5 * |w|^2 + C * sum(log-loss)``, with an unpenalised intercept. "Member order" is :data:`CANDIDATES`'
order (fuse's three members as fuse lists them, then ``snn-xfeat:template=both``, then ``ncc``). The
"p < 0.05" of the qualification is the night one's (the condition where fewer failures are required).

Inputs: ``fuse``'s members from ``benchmarks/lighterglue_fuse.py members`` (fused offline with
``FusedAligner.fuse`` as that screen does; checked there against ``tralign evaluate``) and a
``tralign evaluate`` run of the two others, clean and night 0.9 (condition seed 0)::

    tralign evaluate ../shared/data/stromovka --condition clean --condition night --severity 0.9 \\
        -m ncc -m snn-xfeat:template=both --threads 1 -q -o /work/runs/arbiter/strom
    tralign evaluate ../shared/data/michigan --protocol all-pairs --condition clean --condition night --severity 0.9 \\
        -m ncc -m snn-xfeat:template=both --threads 1 -q -o /work/runs/arbiter/mich
    python benchmarks/arbiter_lodo.py michigan=/work/runs/lgfuse/mich,/work/runs/arbiter/mich \\
        stromovka=/work/runs/lgfuse/strom,/work/runs/arbiter/strom --json docs/results/arbiter-lodo.json
    # and -in-sample.json, -pool.json, -coefficients.json beside it

Failure: ``|error| > 35 px`` or no estimate. The pair ids and truths of the two sources must agree.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import error_or_inf, is_failure, no_estimate

THRESHOLD = 35.0
C_PENALTY = 1.0
CONDITIONS = ("clean", "night-0.9")
NIGHT_SUFFIX = "@night-s0.9"
FUSE, STAR, XFEAT, SNN, BOTH, NCC = (
    "fuse",
    "grief-star-brief",
    "grief-xfeat:scale=0.5",
    "snn-xfeat",
    "snn-xfeat:template=both",
    "ncc",
)
#: the six candidates, in the order that breaks ties
CANDIDATES = (FUSE, STAR, XFEAT, SNN, BOTH, NCC)
FEATURES = (*(f"is {c}" for c in CANDIDATES), "confidence", "others within 35 px", "fuse confidence")

#: one pair: candidate -> (shift or None, confidence or None), and the truth
Answers = dict[str, tuple[float | None, float | None]]


# --- the rule ------------------------------------------------------------------------------------


def features(answers: Answers) -> dict[str, np.ndarray]:
    """Selectable candidate -> its raw feature vector (:data:`FEATURES`), for one pair."""
    fuse_conf = answers[FUSE][1] or 0.0
    out = {}
    for i, c in enumerate(CANDIDATES):
        shift, conf = answers[c]
        if no_estimate(shift):
            continue
        near = sum(1 for o in CANDIDATES if o != c and not no_estimate(answers[o][0]) and agree(answers[o][0], shift))
        onehot = np.zeros(len(CANDIDATES))
        onehot[i] = 1.0
        out[c] = np.concatenate([onehot, [conf or 0.0, float(near), fuse_conf]])
    return out


def agree(a: float, b: float) -> bool:
    """Two answers within the failure threshold of each other (the "others within 35 px" feature)."""
    return error_or_inf(a, b) <= THRESHOLD


def is_right(shift: float | None, gt: float) -> bool:
    return not is_failure(shift, gt, THRESHOLD)


class Arbiter:
    """Standardisation and logistic weights fitted on one set (:meth:`fit`); :meth:`choose` picks per pair."""

    def __init__(self, mean: np.ndarray, std: np.ndarray, weights: np.ndarray, intercept: float):
        self.mean, self.std, self.weights, self.intercept = mean, std, weights, intercept

    @classmethod
    def fit(cls, pairs: list[tuple[Answers, float]], c_penalty: float = C_PENALTY) -> Arbiter:
        from scipy.optimize import minimize

        xs, ys = [], []
        for answers, gt in pairs:
            for c, x in features(answers).items():
                xs.append(x)
                ys.append(1.0 if is_right(answers[c][0], gt) else 0.0)
        x_raw, y = np.array(xs), np.array(ys)
        mean, std = x_raw.mean(axis=0), x_raw.std(axis=0)
        std = np.where(std > 0, std, 1.0)
        x = (x_raw - mean) / std
        sign = 2 * y - 1

        def loss(theta: np.ndarray) -> tuple[float, np.ndarray]:
            w, b = theta[:-1], theta[-1]
            margin = sign * (x @ w + b)
            nll = np.logaddexp(0.0, -margin)
            grad_margin = -sign * _sigmoid(-margin)
            grad = np.concatenate([w + c_penalty * (x.T @ grad_margin), [c_penalty * grad_margin.sum()]])
            return float(0.5 * w @ w + c_penalty * nll.sum()), grad

        done = minimize(loss, np.zeros(x.shape[1] + 1), jac=True, method="L-BFGS-B", options={"maxiter": 10_000, "gtol": 1e-9})
        if not done.success:
            raise RuntimeError(f"logistic fit did not converge: {done.message}")
        return cls(mean, std, done.x[:-1], float(done.x[-1]))

    def probability(self, x: np.ndarray) -> float:
        return float(_sigmoid(np.array([((x - self.mean) / self.std) @ self.weights + self.intercept]))[0])

    def choose(self, answers: Answers) -> str | None:
        """The candidate answered (None: no candidate has an estimate); ties go to the earlier of :data:`CANDIDATES`."""
        best, best_p = None, -math.inf
        for c, x in features(answers).items():  # CANDIDATES' order: a later one must be strictly better
            p = self.probability(x)
            if p > best_p:
                best, best_p = c, p
        return best

    def coefficients(self) -> dict[str, Any]:
        return {
            "standardised weights": dict(zip(FEATURES, map(float, self.weights), strict=True)),
            "intercept": self.intercept,
            "mean": dict(zip(FEATURES, map(float, self.mean), strict=True)),
            "std": dict(zip(FEATURES, map(float, self.std), strict=True)),
        }


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return np.exp(-np.logaddexp(0.0, -z))


def arbiter_failed(arbiter: Arbiter, answers: Answers, gt: float) -> bool:
    chosen = arbiter.choose(answers)
    return chosen is None or not is_right(answers[chosen][0], gt)


def qualifies(rows: list[dict[str, Any]]) -> tuple[bool, str]:
    """The rule's qualification, over the out-of-sample rows (one per reported set and condition)."""
    by = {(r["reported_on"], r["condition"]): r for r in rows}
    sets = sorted({r["reported_on"] for r in rows})
    why = []
    for s in sets:
        clean, night = by[(s, "clean")], by[(s, "night-0.9")]
        if clean["failures_arbiter"] > clean["failures_fuse"]:
            why.append(f"fails more often by day on {s} ({clean['failures_fuse']} -> {clean['failures_arbiter']})")
        if night["failures_arbiter"] >= night["failures_fuse"]:
            why.append(f"not fewer night failures on {s} ({night['failures_fuse']} -> {night['failures_arbiter']})")
    if not any(by[(s, "night-0.9")]["p_better"] < 0.05 for s in sets):
        why.append("no reported set has p < 0.05 at night")
    if why:
        return False, "; ".join(why)
    return True, "on both reported sets no more clean failures and fewer night failures, p < 0.05 at night on at least one"


# --- the answers ---------------------------------------------------------------------------------


def _number(value: Any) -> float | None:
    return None if value is None or not np.isfinite(value) else float(value)


def answers_of(members_root: Path, run: Path) -> dict[str, dict[str, tuple[Answers, float]]]:
    """condition -> pair id -> (the six answers, the truth), both sources checked to hold the same pairs and truths."""
    from common import need_folder
    from lighterglue_fuse import MEMBERS, _fused_spec, load
    from night_fusion import MemoFusion, fuse_all

    from tralign.evaluation.store import load_results

    frame = load_results(need_folder(run))
    others: dict[str, dict[str, tuple[float | None, float | None, float]]] = {BOTH: {}, NCC: {}}
    for method, pid, est, conf, gt in zip(
        frame["method"], frame["pair_id"], frame["estimate"], frame["confidence"], frame["gt"], strict=True
    ):
        if method in others:
            others[str(method)][str(pid)] = (_number(est), _number(conf), float(gt))
    fusion = MemoFusion(members=_fused_spec("fuse"))
    out = {}
    for cond in CONDITIONS:
        rows = load(need_folder(members_root / cond))["rows"]
        ids = sorted(rows[STAR])
        for k in MEMBERS["fuse"]:
            if sorted(rows[k]) != ids:
                raise SystemExit(f"{members_root / cond}/members.pkl: {k} holds other pairs than {STAR}")
        in_cond = {m: {p: v for p, v in d.items() if p.endswith(NIGHT_SUFFIX) == (cond != "clean")} for m, d in others.items()}
        for m, d in in_cond.items():
            if sorted(d) != ids:
                missing, extra = sorted(set(ids) - set(d)), sorted(set(d) - set(ids))
                raise SystemExit(
                    f"{run}: {m} {cond} pairs differ from {members_root / cond}: missing {missing[:3]}, extra {extra[:3]}"
                )
        fused = fuse_all(fusion, [{p: rows[k][p] for p in ids} for k in MEMBERS["fuse"]])
        table = {}
        for pid in ids:
            gt = float(rows[STAR][pid]["gt"])
            answers: Answers = {FUSE: (fused[pid][0], fused[pid][2])}
            for k in MEMBERS["fuse"]:
                answers[k] = (_number(rows[k][pid]["shift"]), _number(rows[k][pid]["confidence"]))
            for m, d in in_cond.items():
                shift, conf, their_gt = d[pid]
                if abs(their_gt - gt) > 1e-6:
                    raise SystemExit(f"{run}: {m} {pid}: truth {their_gt} but {members_root / cond} says {gt}")
                answers[m] = (shift, conf)
            table[pid] = (answers, gt)
        out[cond] = table
    return out


# --- the screen ----------------------------------------------------------------------------------


def mcnemar_better(base: list[bool], other: list[bool]) -> tuple[int, int, float]:
    from lighterglue_fuse import mcnemar_better as test

    return test(base, other)


def compare_rows(
    arbiter: Arbiter, data: dict[str, dict[str, tuple[Answers, float]]], tuned: str, reported: str
) -> list[dict[str, Any]]:
    out = []
    for cond in CONDITIONS:
        ids = sorted(data[cond])
        base = [not is_right(data[cond][i][0][FUSE][0], data[cond][i][1]) for i in ids]
        new = [arbiter_failed(arbiter, *data[cond][i]) for i in ids]
        chosen = [arbiter.choose(data[cond][i][0]) for i in ids]
        fixed, broken, p = mcnemar_better(base, new)
        out.append(
            {
                "tuned_on": tuned,
                "reported_on": reported,
                "condition": cond,
                "n": len(ids),
                "failures_fuse": int(sum(base)),
                "failures_arbiter": int(sum(new)),
                "fail_pct_fuse": 100.0 * float(np.mean(base)),
                "fail_pct_arbiter": 100.0 * float(np.mean(new)),
                "fixed": fixed,
                "broken": broken,
                "p_better": p,
                "answered by": ", ".join(f"{c} {chosen.count(c)}" for c in (*CANDIDATES, None) if chosen.count(c)),
            }
        )
    return out


def pool_rows(name: str, data: dict[str, dict[str, tuple[Answers, float]]]) -> list[dict[str, Any]]:
    """Each candidate's failures, and the pairs no candidate is right on (what any choice cannot fix)."""
    out = []
    for cond in CONDITIONS:
        table = data[cond]
        row: dict[str, Any] = {"dataset": name, "condition": cond, "n": len(table)}
        for c in CANDIDATES:
            row[f"{c} failures"] = sum(not is_right(a[c][0], gt) for a, gt in table.values())
        row["no candidate right"] = sum(all(not is_right(a[c][0], gt) for c in CANDIDATES) for a, gt in table.values())
        row.update(_missed_by_fuse(table))
        out.append(row)
    return out


def _missed_by_fuse(table: dict[str, tuple[Answers, float]]) -> dict[str, int]:
    """Of the pairs ``fuse`` fails on and some candidate gets right (what a choice could fix): on how many the
    agreement feature points away from every right answer, and on how many one right answer leads both features."""
    fixable = away = leads = 0
    agree, conf = FEATURES.index("others within 35 px"), FEATURES.index("confidence")
    for answers, gt in table.values():
        feats = features(answers)
        right = [c for c in feats if is_right(answers[c][0], gt)]
        wrong = [c for c in feats if c not in right]
        if is_right(answers[FUSE][0], gt) or not right:
            continue
        fixable += 1
        top_wrong_agree = max((feats[c][agree] for c in wrong), default=-1.0)
        top_wrong_conf = max((feats[c][conf] for c in wrong), default=-1.0)
        away += int(top_wrong_agree > max(feats[c][agree] for c in right))
        leads += int(any(feats[c][agree] > top_wrong_agree and feats[c][conf] > top_wrong_conf for c in right))
    return {
        "fuse wrong, another right": fixable,
        "of them: a wrong answer more agreed-with than every right one": away,
        "of them: a right answer more agreed-with and more confident than every wrong one": leads,
    }


def _pairs(data: dict[str, dict[str, tuple[Answers, float]]]) -> list[tuple[Answers, float]]:
    return [data[c][i] for c in CONDITIONS for i in sorted(data[c])]


def main() -> None:
    from common import finish, machine

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sets", nargs=2, help="NAME=MEMBERS_FOLDER,EVALUATE_RUN for each data set")
    parser.add_argument("--json")
    args = parser.parse_args()
    started = machine()
    data = {}
    for item in args.sets:
        name, sep, folders = item.partition("=")
        parts = folders.split(",")
        if not (sep and name and len(parts) == 2):
            raise SystemExit(f"{item!r}: expected NAME=MEMBERS_FOLDER,EVALUATE_RUN")
        data[name] = answers_of(Path(parts[0]), Path(parts[1]))
    arbiters = {name: Arbiter.fit(_pairs(d)) for name, d in data.items()}
    rows, in_sample = [], []
    for tuned, arbiter in arbiters.items():
        for reported in data:
            target = rows if reported != tuned else in_sample
            target += compare_rows(arbiter, data[reported], tuned, reported)
    ok, why = qualifies(rows)
    pool = [r for name, d in data.items() for r in pool_rows(name, d)]
    coefficient_rows = [
        {"fitted on": name, "feature": f, "weight (standardised)": float(w), "mean": float(m), "std": float(s)}
        for name, a in arbiters.items()
        for f, w, m, s in zip((*FEATURES, "intercept"), (*a.weights, a.intercept), (*a.mean, 0.0), (*a.std, 1.0), strict=True)
    ]
    for row in pool + rows + in_sample + coefficient_rows:
        print({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}, flush=True)
    print(f"default candidate: {ok} ({why})")
    finish("arbiter-lodo", {"rows": rows, "default_candidate": ok, "why": why}, args.json, started)
    if args.json:  # each table its own file: a bench-table marker reads a file's "rows"
        for suffix, table in (("in-sample", in_sample), ("pool", pool), ("coefficients", coefficient_rows)):
            label = "in-sample: fitted and applied on the same set, an upper bound, not a result" if suffix == "in-sample" else ""
            extra = {"note": label} if label else {}
            finish(
                f"arbiter-lodo-{suffix}", {"rows": table, **extra}, str(args.json).replace(".json", f"-{suffix}.json"), started
            )


if __name__ == "__main__":
    main()
