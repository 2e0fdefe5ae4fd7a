"""The robustness benchmark: every method on a data set under every synthetic condition at
several severities, and what that costs each method.

The *grid* is the clean pairs plus, for each condition of :mod:`tralign.datasets.conditions`
and each severity, the live images of every pair rendered under it
(:func:`~tralign.datasets.conditions.with_condition`, deterministic per pair, condition,
severity and seed). One such data set is one ordinary run of the evaluation engine, so it is
resumable like any run. A cell's pairs are labelled ``<condition>(synthetic, s=<severity>)``
and tagged ``severity:<severity>``; their ground truth is the clean pair's (no condition moves
the scene; shifts are ``x_live - x_map`` in px).

Per (data set, method) and cell the summary has the failure rate (no estimate or
``|error| > threshold``), median and mean ``|error|``, AURC, and the bootstrap intervals of
:func:`tralign.evaluation.metrics.summarize` (resampling places where the data set names them).

The robustness ratio and the JSON summary are in :mod:`tralign.evaluation.robustness_summary`.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from tralign.datasets.base import Dataset
from tralign.datasets.conditions import CLEAN_NAMES, CONDITIONS, DEFAULT_SEVERITY, _canonical, with_condition
from tralign.errors import ConfigError
from tralign.evaluation.protocol import DEFAULT_SEVERITIES, DEFAULT_THRESHOLD

CLEAN = "clean"
#: a severity as ``f"{s:g}"`` writes it: below 1e-4 that is ``1e-05``, whose cell read as clean (label) or as the
#: default severity (id suffix) when the pattern knew only digits and dots
_SEVERITY = r"(?P<severity>[0-9.]+(?:e[-+]?[0-9]+)?)"
#: a cell's label in the ``condition`` column: ``night(synthetic, s=0.9)``
_LABEL = re.compile(rf"^(?P<name>[a-z-]+)\(synthetic(?:, s={_SEVERITY})?\)$")
#: ``with_condition``'s id suffix: ``@night`` (default severity) or ``@night-s0.9``
_SUFFIX = re.compile(rf"@(?P<name>[a-z]+(?:-[a-z]+)*?)(?:-s{_SEVERITY})?$")


@dataclass(frozen=True)
class Grid:
    """Which cells a robustness run evaluates: ``conditions`` x ``severities``, plus the clean pairs."""

    conditions: tuple[str, ...] = tuple(CONDITIONS)
    severities: tuple[float, ...] = DEFAULT_SEVERITIES
    clean: bool = True
    seed: int = 0

    @classmethod
    def of(cls, conditions: Iterable[str] = (), severities: Iterable[float] = (), seed: int = 0) -> Grid:
        """A grid from names as a user gives them (``clean`` among them, aliases allowed;
        none given: every condition and clean) and severities (none: 0.3, 0.6, 0.9)."""
        names = list(conditions)
        clean = not names or any(n in CLEAN_NAMES for n in names)
        synthetic = [_canonical(n) for n in names if n not in CLEAN_NAMES] or ([] if names else list(CONDITIONS))
        levels = [float(s) for s in severities] or list(DEFAULT_SEVERITIES)
        for s in levels:
            if not 0.0 < s <= 1.0:
                raise ConfigError(f"a robustness severity must be in (0, 1], not {s:g} (the clean pairs are severity 0)")
        if len(set(levels)) != len(levels):
            # the repeated ones, a few: a file's list of 100,000 severities was printed whole
            repeated = sorted(s for s, n in Counter(levels).items() if n > 1)
            more = f" and {len(repeated) - 10} more" if len(repeated) > 10 else ""
            raise ConfigError(f"a severity is given twice: {', '.join(f'{s:g}' for s in repeated[:10])}{more}")
        return cls(tuple(dict.fromkeys(synthetic)), tuple(sorted(levels)), clean, int(seed))

    def cells(self) -> list[tuple[str, float]]:
        """``(condition, severity)`` in table order; the clean cell is ``("clean", 0.0)``."""
        return ([(CLEAN, 0.0)] if self.clean else []) + [(c, s) for c in self.conditions for s in self.severities]

    def to_dict(self) -> dict[str, Any]:
        return {"conditions": list(self.conditions), "severities": list(self.severities), "clean": self.clean, "seed": self.seed}


def cell_label(condition: str, severity: float) -> str:
    return f"{condition}(synthetic, s={severity:g})"


def grid_dataset(dataset: Dataset, grid: Grid) -> Dataset:
    """``dataset``'s clean pairs (if the grid has them) and their renditions in every cell, as one data set.

    Pair ids are :func:`~tralign.datasets.conditions.with_condition`'s (``<id>@night-s0.9``),
    so the cells of a grid, and a plain ``--condition night --severity 0.9`` run, share keys.
    """
    pairs = list(dataset.pairs) if grid.clean else []
    for condition in grid.conditions:
        for severity in grid.severities:
            variant = with_condition(dataset, condition, severity=severity, seed=grid.seed)
            label = cell_label(condition, severity)
            pairs += [replace(p, condition=label, tags=(*p.tags, f"severity:{severity:g}")) for p in variant.pairs]
    names = ([CLEAN] if grid.clean else []) + list(grid.conditions)
    options = {**dataset.options, "conditions": sorted(names), "condition_seed": grid.seed}
    return replace(dataset, pairs=pairs, options=options, problems=list(dataset.problems))


def cell_of(condition: Any, pair_id: Any, tags: Any = "") -> tuple[str, float]:
    """The ``(condition, severity)`` cell of a result row; a pair that is not synthetic is ``("clean", 0)``.

    Reads the grid's label (``night(synthetic, s=0.9)``), else the plain label of a
    ``--condition`` run (``night(synthetic)``) with the severity from a ``severity:`` tag or the
    pair id's suffix (``@night-s0.9``; no suffix: the default severity).
    """
    match = _LABEL.match(str(condition))
    if match is None:
        return CLEAN, 0.0
    name = match.group("name")
    if match.group("severity") is not None:
        return name, float(match.group("severity"))
    for tag in str(tags or "").split(";"):
        if tag.startswith("severity:"):
            return name, float(tag.split(":", 1)[1])
    suffix = _SUFFIX.search(str(pair_id))
    if suffix is not None and suffix.group("severity") is not None:
        return name, float(suffix.group("severity"))
    return name, DEFAULT_SEVERITY


def with_cells(results: pd.DataFrame) -> pd.DataFrame:
    """``results`` with columns ``cell_condition`` and ``cell_severity`` (see :func:`cell_of`)."""
    keys = results[["condition", "pair_id", "tags"]].astype(str).drop_duplicates()
    cells = {(c, p, t): cell_of(c, p, t) for c, p, t in zip(keys["condition"], keys["pair_id"], keys["tags"], strict=True)}
    looked = [
        cells[(c, p, t)]
        for c, p, t in zip(
            results["condition"].astype(str), results["pair_id"].astype(str), results["tags"].astype(str), strict=True
        )
    ]
    return results.assign(cell_condition=[c for c, _ in looked], cell_severity=np.array([s for _, s in looked], dtype=np.float64))


# --- the summary ----------------------------------------------------------------------------

CELL_COLUMNS = [
    "dataset",
    "method",
    "condition",
    "severity",
    "n",
    "failures",
    "fail_rate",
    "fail_rate_lo",
    "fail_rate_hi",
    "median",
    "median_lo",
    "median_hi",
    "mean",
    "mean_lo",
    "mean_hi",
    "coverage",
    "aurc",
    "ci_clusters",
]
_KEY_SEP = "\x1f"


def cell_table(
    results: pd.DataFrame,
    threshold: float = DEFAULT_THRESHOLD,
    ci: bool = True,
    n_resamples: int | None = None,
    seed: int = 0,
    cluster: str | None = "auto",
) -> pd.DataFrame:
    """One row per (dataset, method, cell) in grid order (clean first), from the statistics
    the rest of tralign uses: :func:`~tralign.evaluation.metrics.summarize` (failure rate,
    median, mean and, with ``ci``, their bootstrap intervals resampling ``cluster``) and
    :func:`~tralign.evaluation.confidence.add_confidence_columns` (AURC)."""
    from tralign.evaluation.confidence import add_confidence_columns
    from tralign.evaluation.metrics import summarize

    if results.empty:
        return pd.DataFrame(columns=CELL_COLUMNS)
    cells = with_cells(results)
    # the cell as the grouping key, so one summarize() makes every row with its intervals
    keyed = cells.assign(condition=cells["cell_condition"] + _KEY_SEP + cells["cell_severity"].map("{:g}".format))
    summary = summarize(keyed, by="condition", threshold=threshold, ci=ci, cluster=cluster, n_resamples=n_resamples, seed=seed)
    summary = add_confidence_columns(summary, keyed, by="condition", threshold=threshold)
    summary = summary[summary["group"].astype(str).str.contains(_KEY_SEP)].copy()
    split = summary["group"].astype(str).str.split(_KEY_SEP, expand=True)
    summary["condition"], summary["severity"] = split[0], split[1].astype(float)
    summary["failures"] = np.rint(summary["fail_rate"].astype(float) * summary["n"].astype(float)).astype(int)
    for column in CELL_COLUMNS:
        if column not in summary:
            summary[column] = None
    order = {name: i for i, name in enumerate([CLEAN, *CONDITIONS])}
    first = {key: i for i, key in enumerate(dict.fromkeys(zip(results["dataset"], results["method"], strict=True)))}
    summary = summary.assign(
        _dm=[first[k] for k in zip(summary["dataset"], summary["method"], strict=True)],
        _c=summary["condition"].map(lambda c: order.get(c, len(order))),
    )
    summary = summary.sort_values(["_dm", "_c", "condition", "severity"], kind="stable")
    return summary[CELL_COLUMNS].reset_index(drop=True)


def is_robustness_run(results: pd.DataFrame) -> bool:
    """Whether the results hold clean pairs and synthetic pairs (what the robustness section needs)."""
    if results.empty:
        return False
    synthetic = results["condition"].astype(str).str.contains(r"\(synthetic", regex=True)
    return bool(synthetic.any() and (~synthetic).any())


__all__ = [
    "CLEAN",
    "DEFAULT_SEVERITIES",
    "Grid",
    "cell_label",
    "cell_of",
    "cell_table",
    "grid_dataset",
    "is_robustness_run",
    "with_cells",
]
