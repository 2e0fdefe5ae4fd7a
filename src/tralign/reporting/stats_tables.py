"""The statistics of a run as :class:`~tralign.reporting.tables.Table` objects.

Used by the report and by ``summary`` / ``compare``, so that every page and terminal shows
the same numbers, the same ranking rule, intervals and test families. Errors are absolute
errors of shifts ``x_live - x_map`` in px; a pair without an estimate is a failure.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from tralign.evaluation import stats
from tralign.evaluation.metrics import RANKING_RULE, overall_rows, rank_methods, summarize
from tralign.reporting.summary import summary_table
from tralign.reporting.tables import (
    Formatter,
    Span,
    Table,
    fmt_2,
    fmt_int,
    fmt_p,
    fmt_pct,
    fmt_px,
    fmt_span,
    fmt_w,
)

ALTERNATIVE_WORDS = {
    "method-smaller": "h1: the method's errors are smaller than the baseline's",
    "less": "h1: the method's errors are smaller than the baseline's",
    "method-larger": "h1: the method's errors are larger than the baseline's",
    "greater": "h1: the method's errors are larger than the baseline's",
    "two-sided": "h1: the errors differ",
}


#: why the pairs of one cluster go together, by what ``ci_clusters`` says was resampled
_TOGETHER = {
    "places": "the pairs of a place are resampled together, since they share images and scenery",
    "traversals": "the pairs of a traversal are resampled together",
    "conditions": "the pairs of a condition are resampled together",
    "pairs": "each pair on its own, as if the pairs were independent",
}


def interval_note(confidence: float, n_resamples: int, seed: int, clusters: str | None) -> str:
    """The sentence under a table of bootstrap intervals; ``clusters`` is a ``ci_clusters`` value
    ("10 places", "40 pairs", ...; several joined by " or "), None where nothing was scored."""
    how = (
        f"{100 * confidence:g}% bootstrap intervals (BCa where it is defined, else percentile; "
        f"{n_resamples} resamples, seed {seed})"
    )
    if not clusters:
        return f"{how}: none here, no pair has ground truth."
    kind = clusters.split(" or ")[0].split(" ")[-1]
    why = _TOGETHER.get(kind, f"the pairs of one of the {kind} are resampled together")
    if any(part.split(" ")[0] in ("0", "1") for part in clusters.split(" or ")):
        why += "; a single one gives no interval"
    return f"{how} resampling {clusters}: {why}."


def _clusters(frame: pd.DataFrame) -> str | None:
    """The table's distinct ``ci_clusters`` values (methods run on other pairs resample other clusters)."""
    values = [str(v) for v in dict.fromkeys(frame["ci_clusters"].dropna())]
    return " or ".join(values) if values else None


def group_label(group: str, by: str) -> str:
    """How a group of ``by`` is shown: a group literally called ``all`` (a condition named so) as
    ``all (condition)``, so that it is not read as the overall row ``all`` over every pair."""
    return f"{group} ({by})" if group == "all" else group


def shown_groups(frame: pd.DataFrame, by: str) -> pd.DataFrame:
    """``frame`` (rows of ``dataset``, ``method``, ``group``; each method's overall row first) with its
    groups called ``all`` relabelled by :func:`group_label`; the overall rows keep ``all``."""
    overall = overall_rows(frame)
    groups = [g if is_overall else group_label(str(g), by) for g, is_overall in zip(frame["group"], overall, strict=True)]
    return frame.assign(group=groups)


def summary_tables(
    results: pd.DataFrame,
    by: str | None,
    threshold: float,
    ci: bool = False,
    n_resamples: int = 999,
    seed: int = 0,
    cluster: str | None = "auto",
    summary: pd.DataFrame | None = None,
) -> list[Table]:
    """One table per data set: overall (``by=None``, ranked, with intervals if ``ci``) or per group.
    ``summary``: ``metrics.summarize`` of ``results`` with these options, when the caller has it already."""
    out = []
    if summary is None:
        summary = summarize(
            results, by=by, threshold=threshold, ci=ci and by is None, cluster=cluster, n_resamples=n_resamples, seed=seed
        )
    if by is None:
        ranked = rank_methods(summary)
        order = {d: i for i, d in enumerate(results["dataset"].unique())}
        ranked = ranked.assign(_d=ranked["dataset"].map(order)).sort_values(["_d", "rank"], kind="stable")
        summary = ranked[["rank", *summary.columns]]
    else:
        # the overall rows by position: a group == "all" test also dropped a condition called "all"
        summary = shown_groups(summary, by)[~overall_rows(summary)]
    for dataset, frame in summary.groupby("dataset", sort=False):
        if frame.empty:
            continue
        if by is not None and frame["group"].nunique() < 2:
            continue  # one value only: the same as the overall table
        keep = ("rank", "method") if by is None else ("method", "group")
        table = summary_table(frame, threshold, keep=keep, rename_group=by)
        if by is None:
            table.title = f"{dataset}: summary"
            table.note = f"Rank: {RANKING_RULE}."
            if ci and "ci_clusters" in frame:
                table.note += " " + interval_note(0.95, n_resamples, seed, _clusters(frame))
        else:
            table.title = f"{dataset}: by {by}"
        table.collapsed = by is not None and len(frame) > 40
        table.ident = f"{dataset}-{by or 'summary'}"
        table.n_text_columns = None
        out.append(table)
    return out


def thesis_tables(results: pd.DataFrame, by: str, threshold: float) -> list[Table]:
    out = []
    for dataset, frame in results.groupby("dataset", sort=False):
        if frame[by].astype(str).nunique() > 8:
            continue  # a wide table with a dozen columns is unreadable; the long form covers it
        wide = stats.thesis_table(frame, by=by, threshold=threshold)
        if wide.empty:
            continue
        wide = wide.drop(columns=["dataset"]).rename(columns={"all": group_label("all", by)})  # the overall one is "All"
        if wide.shape[1] == 4:  # one group only, identical to All
            wide = wide.drop(columns=[wide.columns[2]])

        def fmt_for(row_stat: str) -> Formatter:
            return {"N": fmt_int, "Skew": fmt_2, "Kurtosis": fmt_2}.get(row_stat, fmt_px)

        # formats depend on the row (N vs mean...): pre-format the value columns to text
        cells = wide.copy().astype(object)
        for col in wide.columns[2:]:
            cells[col] = [fmt_for(s)(v) for s, v in zip(wide["statistic"], wide[col], strict=False)]
        out.append(
            Table(
                f"{dataset}: thesis layout by {by} (|error| px over pairs with an estimate; "
                f"Kurtosis is excess kurtosis; Fail % at {threshold:g} px)",
                cells.reset_index(drop=True),
                ident=f"{dataset}-thesis",
            )
        )
    return out


def distribution_tables(results: pd.DataFrame, by: str | None) -> list[Table]:
    dist = stats.distribution_table(results, by=by)
    out = []
    for dataset, frame in dist.groupby("dataset", sort=False):
        overall = overall_rows(frame)
        if by is not None and frame.loc[~overall, "group"].nunique() < 2:
            frame = frame[overall]  # one group only: its rows would repeat the overall ones
        elif by is not None:
            frame = shown_groups(frame, by)
        frame = frame.drop(columns=["dataset"]).rename(columns={"n_estimated": "est.", "kurtosis": "excess kurtosis"})
        out.append(
            Table(
                f"{dataset}: distribution shape of |error| (population moments)",
                frame.reset_index(drop=True),
                {"est.": fmt_int, "skew": fmt_2, "excess kurtosis": fmt_2},
                note="Normality is called plausible when |skew| < 0.5 and |excess kurtosis| < 1 (thesis §5.4 rule of thumb).",
                collapsed=len(frame) > 40,
                ident=f"{dataset}-shape",
            )
        )
    return out


def _paired_group(group: str, family: str) -> str:
    """A paired row's group as shown: in a family ``DATASET: by BY`` by :func:`group_label` (a condition
    called ``all`` read as the overall test of the family ``DATASET: all pairs``)."""
    _, by_family, by = family.rpartition(": by ")
    return group_label(group, by) if by_family else group


def paired_display(rows: Sequence[stats.PairedResult], wide: bool = True) -> tuple[pd.DataFrame, dict[str, Formatter]]:
    """Paired rows as a display frame: raw and Holm p, family, intervals and the verdict."""
    frame = stats.paired_frame(rows)
    data = {
        "family": [f.split(": ", 1)[-1] for f in frame["family"]],
        "group": [_paired_group(str(g), str(f)) for g, f in zip(frame["group"], frame["family"], strict=True)],
        "baseline": frame["baseline"],
        "method": frame["method"],
        "n (both)": frame["n"],
        "only baseline": frame["only_baseline"],
        "only method": frame["only_method"],
        "neither": frame["neither"],
        "median baseline px": frame["median_baseline"],
        "median method px": frame["median_method"],
        "median d px": frame["median_diff"],
        "median d 95% CI": [Span(a, b) for a, b in zip(frame["median_diff_lo"], frame["median_diff_hi"], strict=False)],
        "Δ fail %": frame["fail_diff"],
        "Δ fail 95% CI": [Span(a, b) for a, b in zip(frame["fail_diff_lo"], frame["fail_diff_hi"], strict=False)],
        "W": frame["w"],
        "p": frame["p"],
        "p (Holm)": frame["p_holm"],
        "smallest possible p": frame["min_p"],
        "rank-biserial r": frame["effect"],
        "t": frame["t"],
        "p (t-test)": frame["p_t"],
        "verdict": frame["verdict"],
        "normality of differences": frame["diff_verdict"],
        "note": frame["note"],
    }
    if not wide:
        for col in (
            "only baseline",
            "only method",
            "neither",
            "median baseline px",
            "median method px",
            "t",
            "normality of differences",
            "smallest possible p",
        ):
            data.pop(col)
    shown = pd.DataFrame(data)
    if "dataset" in frame and frame["dataset"].nunique() > 1:
        shown.insert(0, "dataset", frame["dataset"])
    fmts: dict[str, Formatter] = {
        "n (both)": fmt_int,
        "only baseline": fmt_int,
        "only method": fmt_int,
        "neither": fmt_int,
        "median baseline px": fmt_px,
        "median method px": fmt_px,
        "median d px": fmt_px,
        "median d 95% CI": fmt_span(),
        "Δ fail %": fmt_pct,
        "Δ fail 95% CI": fmt_span(100.0),
        "W": fmt_w,
        "p": fmt_p,
        "p (Holm)": fmt_p,
        "smallest possible p": fmt_p,
        "rank-biserial r": fmt_2,
        "t": fmt_2,
        "p (t-test)": fmt_p,
    }
    return shown, fmts


def paired_note(alternative: str, alpha: float, how: str = "") -> str:
    return (
        f"{how + '. ' if how else ''}One-sided Wilcoxon signed-rank test on the pairs where both methods have an "
        f"estimate ({ALTERNATIVE_WORDS[alternative]}; d = e_method − e_baseline; W = sum of ranks of positive d for a "
        "one-sided test); it assumes independent pairs. Holm correction within each family (one per data set and "
        f"grouping: 'all pairs', 'by condition', ...), raw p shown beside it; a test whose smallest possible p at its n "
        f"exceeds alpha = {alpha:g} is marked and left out of its family. Δ fail % = method − baseline on the pairs "
        "both attempted (missing estimates are failures). The verdict claims a difference only where a paired "
        "bootstrap interval excludes 0, and gives none where it resampled too few clusters for that to mean anything "
        "(fewer than 6 at 95 %: all of 5 moving one way happens by chance 3 % of the time on each side). "
        "Rank-biserial r < 0: the method's errors are smaller; the t-test is run only where the differences look "
        "normal."
    )


def paired_tables(rows: Sequence[stats.PairedResult], alternative: str, how: str, alpha: float = 0.05) -> list[Table]:
    out = []
    frame = stats.paired_frame(rows)
    for dataset in frame["dataset"].unique():
        sub = [r for r in rows if r.dataset == dataset]
        shown, fmts = paired_display(sub)
        out.append(
            Table(
                f"{dataset}: paired comparison ({how})",
                shown,
                fmts,
                note=paired_note(alternative, alpha),
                ident=f"{dataset}-paired",
            )
        )
    return out


def kpi_tables(results: pd.DataFrame, threshold: float) -> list[Table]:
    kpis = stats.sequence_kpis(results, threshold)
    out = []
    for dataset, frame in kpis.groupby("dataset", sort=False):
        frame = frame.drop(columns=["dataset"])
        names = {"traversals": "traversals", "max_run": "longest failure run", "mean_longest_run": "mean longest run"}
        names.update(
            {c: f"% traversals with run ≥ {c.rsplit('_', 1)[1]}" for c in frame.columns if c.startswith("share_run_ge_")}
        )
        fmts: dict[str, Formatter] = {"traversals": fmt_int, "longest failure run": fmt_int, "mean longest run": fmt_2}
        fmts.update({v: fmt_pct for k, v in names.items() if k.startswith("share_run_ge_")})
        out.append(
            Table(
                f"{dataset}: consecutive failures per traversal",
                frame.rename(columns=names).reset_index(drop=True),
                fmts,
                note=f"A failure is no estimate or |error| > {threshold:g} px; a run is consecutive failures "
                "along a traversal in position order (the robot gets lost after a few in a row).",
                ident=f"{dataset}-kpi",
            )
        )
    return out
