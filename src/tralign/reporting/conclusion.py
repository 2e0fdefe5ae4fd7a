"""What a run shows, in words: the paragraph at the top of a report, one per data set.

It names the method with the fewest failures (no estimate or |error| above the threshold, the
ranking's first key), states a tie as a tie when several share that failure rate, and says which
methods the paired tests tell apart from their baseline beyond noise and which they do not (the
verdict of :func:`tralign.evaluation.stats.compare_methods`: a difference is claimed only where
a paired bootstrap interval excludes 0). Nothing here is computed anew: it reads the summary
and the paired tests the report's tables show.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import pandas as pd

from tralign.evaluation.protocol import SINGLE_TRACK, track_of

NO_DIFFERENCE = "no difference beyond noise"
NO_VERDICT = "no verdict:"  # the start of the verdict of an interval over too few clusters


def _and(items: Sequence[str]) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _pct(value: Any) -> str:
    return f"{100 * float(value):.1f} %"


def _interval(row: pd.Series) -> str:
    lo, hi = row.get("fail_rate_lo"), row.get("fail_rate_hi")
    if lo is None or hi is None or pd.isna(lo) or pd.isna(hi):
        return ""
    return f" (95 % CI {100 * float(lo):.1f}–{100 * float(hi):.1f} %)"


def _median(row: pd.Series) -> str:
    value = row.get("median")
    return "no estimate at all" if value is None or pd.isna(value) else f"{float(value):.1f} px"


def _leader_sentence(frame: pd.DataFrame, threshold: float) -> str:
    failures = f"failures (no estimate or |error| > {threshold:g} px)"
    if len(frame) == 1:
        row = frame.iloc[0]
        return f"{row['method']} fails on {_pct(row['fail_rate'])}{_interval(row)}; median |error| {_median(row)}."
    best = float(frame.iloc[0]["fail_rate"])
    tied = frame[[math.isclose(float(f), best, abs_tol=1e-12) for f in frame["fail_rate"]]]
    if len(tied) > 1:
        medians = _and([f"{m} {_median(r)}" for m, (_, r) in zip(tied["method"], tied.iterrows(), strict=False)])
        return f"{_and(list(tied['method']))} tie for the fewest {failures}: {_pct(best)} each (median |error| {medians})."
    row = frame.iloc[0]
    return f"{row['method']} has the fewest {failures}: {_pct(best)}{_interval(row)}, median |error| {_median(row)}."


def _tests_sentences(rows: Sequence[Any]) -> list[str]:
    """Per baseline: which methods differ from it beyond noise (and how), which do not."""
    out = []
    for baseline in dict.fromkeys(r.baseline for r in rows):
        mine = [r for r in rows if r.baseline == baseline and r.method != baseline]
        undecided = [r for r in mine if r.verdict.startswith(NO_VERDICT)]
        differ = [r for r in mine if r.verdict not in ("", NO_DIFFERENCE) and r not in undecided]
        same = [r.method for r in mine if r.verdict == NO_DIFFERENCE]
        if differ:
            how = "; ".join(f"{r.method} has {_and(r.verdict.split(': ', 1)[-1].split(', '))}" for r in differ)
            out.append(f"Paired tests against {baseline}, beyond noise: {how}.")
        if same:
            out.append(f"{_and(same)} cannot be told apart from {baseline} beyond noise (paired tests).")
        if undecided:
            why = undecided[0].verdict.removeprefix(NO_VERDICT).strip()
            out.append(f"No verdict for {_and([r.method for r in undecided])} against {baseline}: {why}.")
    return out


def _fewer_pairs_sentence(frame: pd.DataFrame, n: int) -> list[str]:
    """Where some methods have fewer pairs than the others (a run in progress or interrupted, a
    method run with --limit or --sample beside a full run), say so: each failure rate is over the
    method's own pairs, so the leader may have been measured on other, easier ones."""
    fewer = frame[frame["n"].astype(int) < n]
    if fewer.empty:
        return []
    counts = _and([f"{m} {int(k)}" for m, k in zip(fewer["method"], fewer["n"], strict=False)])
    return [
        f"Not every method has all {n} pairs ({counts}): each failure rate is over the method's own pairs; "
        "the paired tests compare the pairs both have."
    ]


def _unscored_sentence(frame: pd.DataFrame) -> list[str]:
    """Methods with no pair to score (every pair an input error, or none with a ground truth):
    the paragraph counted and ranked only the others without naming them, as if they had not run."""
    if frame.empty:
        return []
    names = []
    for _, row in frame.iterrows():
        errors = row.get("n_input_errors")
        names.append(
            f"{row['method']} ({int(errors)} input errors)"
            if errors is not None and not pd.isna(errors) and errors
            else str(row["method"])
        )
    verb = "has" if len(names) == 1 else "have"
    return [f"{_and(names)} {verb} no pair to score (input errors or no ground truth): not counted above."]


def conclusion(ranked: pd.DataFrame, rows: Sequence[Any], threshold: float) -> list[str]:
    """One paragraph per data set from ``ranked`` (``metrics.rank_methods`` of the overall summary,
    with or without interval columns) and the report's paired tests ``rows`` (their ``all`` groups)."""
    paragraphs = []
    tracks = ranked["method"].map(track_of)
    for (dataset, track), frame in ranked.groupby([ranked["dataset"], tracks], sort=False):
        unscored = frame[frame["fail_rate"].isna()]
        frame = frame[frame["fail_rate"].notna()].sort_values("rank", kind="stable")
        if frame.empty:
            continue
        n = int(frame["n"].max())
        name = dataset if track == SINGLE_TRACK else f"{dataset}, {track} track"
        words = [f"{name}: {n} pairs, {len(frame)} method{'s' if len(frame) > 1 else ''}.", _leader_sentence(frame, threshold)]
        words += _fewer_pairs_sentence(frame, n) + _unscored_sentence(unscored)
        members = set(frame["method"])
        # the overall tests by their family: a condition may be called "all" too
        overall = [r for r in rows if r.dataset == dataset and r.family == f"{dataset}: all pairs" and r.method in members]
        words += _tests_sentences(overall)
        if len(frame) > 1 and not overall:
            words.append("No paired test was run.")
        paragraphs.append(" ".join(words))
    return paragraphs
