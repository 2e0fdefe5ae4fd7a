"""Pieces shared by several commands."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import typer
from rich.console import Console
from rich.markup import escape

from tralign.datasets import Dataset, open_dataset
from tralign.evaluation.protocol import GROUPINGS
from tralign.reporting.formats import FORMATS

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID

console = Console(stderr=True)

#: what a bootstrap may resample (``--cluster`` of summary, compare and report)
CLUSTERS = ("auto", "none", "position", "sequence", "condition")


# --cluster, --resamples and --seed as compare and report declare them (summary's speak of --ci)
CLUSTER_OPTION = typer.Option(
    "auto",
    "--cluster",
    help="What the bootstrap resamples: auto (places where the data set "
    "names them), none (independent pairs), position, sequence or condition.",
)
#: more bootstrap resamples change nothing a table shows, and 10**20 would never finish
MAX_RESAMPLES = 100_000
RESAMPLES_OPTION = typer.Option(999, "--resamples", min=1, max=MAX_RESAMPLES, help="Bootstrap resamples per interval.")
#: the largest seed a run can keep: seeds are stored as int64 (Parquet columns, torch's generator)
SEED_MAX = 2**63 - 1
# min=0: numpy seeds a generator with a non-negative integer only (-1 was a traceback)
SEED_OPTION = typer.Option(0, "--seed", min=0, help="Seed of the bootstrap.")


def overwrite_option(what: str) -> Any:
    """``--overwrite`` of a command that writes ``what`` into ``--out`` once, at its end (simulate, replay)."""
    return typer.Option(False, "--overwrite", help=f"Replace the {what} of an earlier run in --out.")


def refuse_earlier_results(out: Path, names: Sequence[str], overwrite: bool) -> None:
    """Stop, before any work, when ``out`` holds one of ``names`` from an earlier run and ``overwrite`` is not set.

    These commands are not resumable and write their results only at the end: the earlier results
    would be replaced silently, after minutes of work, by a run the user may have meant elsewhere."""
    from tralign.errors import ConfigError

    found = [name for name in names if (out / name).exists()]
    if found and not overwrite:
        raise ConfigError(
            f"{out} holds the results of an earlier run ({', '.join(found)}): give --overwrite to replace them, or another --out"
        )


def rerun_changed_option(results: str) -> Any:
    """``--rerun-changed`` of a command that writes run folders; ``results``: where its results are, in words."""
    return typer.Option(
        False,
        "--rerun-changed",
        help=f"When images or ground truth changed since {results} were computed, compute those pairs again "
        "(default: refuse, naming the changed files).",
    )


#: what --select of compare and report may pick the best method by
SELECT_BY = ("rank", "mean", "median", "rmse", "std", "fail_rate")


def alpha_option() -> Any:
    """--alpha as compare and report declare it (a function: it needs :func:`number_range`)."""
    return typer.Option(
        0.05,
        help="Significance level: tests that cannot reach it at their n are marked.",
        callback=number_range(0, 1, low_open=True, high_open=True),
    )


def number_range(low: float | None = None, high: float | None = None, low_open: bool = False, high_open: bool = False) -> Any:
    """A typer option callback refusing a value (or any value of a list) that is not a finite
    number in the range: click's own ``min``/``max`` let ``nan`` through, and ``inf`` or a
    negative threshold would give a silently wrong number."""
    shown = " and ".join(
        part
        for part in (
            None if low is None else f"{'>' if low_open else '>='} {low:g}",
            None if high is None else f"{'<' if high_open else '<='} {high:g}",
        )
        if part
    )

    def check(value: Any) -> Any:
        for item in value if isinstance(value, (list, tuple)) else [value]:
            if item is None:
                continue
            bad = not math.isfinite(item)
            bad = bad or (low is not None and (item <= low if low_open else item < low))
            bad = bad or (high is not None and (item >= high if high_open else item > high))
            if bad:
                raise typer.BadParameter(f"must be a finite number{' ' + shown if shown else ''}, not {item:g}")
        return value

    return check


def check_cluster(cluster: str) -> None:
    if cluster not in CLUSTERS:
        raise typer.BadParameter(f"--cluster must be one of {', '.join(CLUSTERS)}")


def throttled_progress(bar: Progress, task: TaskID, every: float) -> Callable[[int, int, str], None]:
    """A ``(done, total, what)`` callback for ``bar`` (made with ``auto_refresh=False``) that
    redraws it at most every ``every`` seconds, and once at the end.

    The bar is drawn from the work, not by rich's refresh thread: with no other thread alive,
    worker processes can be forked (milliseconds) instead of started as fresh interpreters.
    """
    last_refresh = 0.0

    def progress(done: int, total: int, what: str) -> None:
        nonlocal last_refresh
        now = time.monotonic()
        refresh = done == total or now - last_refresh >= every
        bar.update(task, completed=done, total=total, description=what, refresh=refresh)
        if refresh:
            last_refresh = now

    return progress


#: data problems printed per data set: a ground-truth file of a million bad lines printed a
#: million lines (minutes of a scrolling terminal before the first pair)
MAX_PRINTED_PROBLEMS = 20


def print_problems(ds: Dataset, limit: int = MAX_PRINTED_PROBLEMS) -> None:
    """The data set's loader problems, at most ``limit`` of them, then how many more there are."""
    for problem in ds.problems[:limit]:
        console.print(f"[yellow]data problem:[/] {escape(str(problem))}", highlight=False)
    if len(ds.problems) > limit:
        more = len(ds.problems) - limit
        console.print(
            f"[yellow]data problem:[/] ... and {more} more in {ds.name} (`tralign validate --max-lines N` lists them)",
            highlight=False,
        )


def load_datasets(paths: list[Path], loader: str | None = None, **options: Any) -> list[Dataset]:
    datasets = []
    for path in paths:
        ds = open_dataset(path, loader=loader, **options)
        print_problems(ds)
        datasets.append(ds)
    from tralign.evaluation.experiment import unique_names

    unique_names(datasets, paths)
    return datasets


def say(text: str) -> None:
    """A line for the user on stderr, verbatim: paths may hold rich markup such as ``[x]``."""
    console.print(text, markup=False, highlight=False)


def command_line() -> str:
    return " ".join(["tralign", *sys.argv[1:]])


def choices(values: Sequence[str]) -> Any:
    """A ``Literal`` of ``values``: typer then lists them in ``--help`` and refuses anything else."""
    return Literal[tuple(values)]


def _loader_names() -> list[str]:
    from tralign.datasets import LOADERS

    return LOADERS.names()


def _condition_names() -> list[str]:
    from tralign.datasets.conditions import CLEAN_NAMES
    from tralign.images.conditions import CONDITIONS

    return [*CLEAN_NAMES, *CONDITIONS]


if TYPE_CHECKING:
    # mypy reads neither a Literal built at run time nor a call in an annotation: to it an option
    # of these choices is the str that typer passes on once it has checked the value
    LoaderName = str
    ClusterName = str
    SelectBy = str
    FormatName = str
    Grouping = str
    GroupingOrNone = str

    # not StrEnum: the Enum(type=str) made below is this, and its str() is not its value
    class ConditionName(str, Enum):  # noqa: UP042
        """The members are made at run time, below."""

else:
    #: every registered data-set layout (built-in and plug-ins), so ``--loader`` help cannot fall behind
    LoaderName = choices(_loader_names())
    ClusterName = choices(CLUSTERS)
    SelectBy = choices(SELECT_BY)
    FormatName = choices(FORMATS)
    Grouping = choices(GROUPINGS)
    #: compare's --by, which "none" turns off
    GroupingOrNone = choices([*GROUPINGS, "none"])
    #: an Enum, not a Literal: typer takes no list of Literal (``--condition`` repeats)
    ConditionName = Enum("ConditionName", {name: name for name in _condition_names()}, type=str)
#: every protocol of the built-in loaders; each loader says which of them it takes
Protocol = Literal["all-pairs", "first-session", "reference"]
#: evaluate also takes the tracks (tralign.datasets.tracks.TRACKS) and ``single`` (the loader's default pairs)
EvaluateProtocol = Literal[
    "all-pairs", "first-session", "reference", "single", "multi-experience", "multi-experience-all", "sequence"
]
OutputFormat = Literal["table", "json", "csv", "markdown"]
Alternative = Literal["method-smaller", "method-larger", "two-sided"]
Statistic = Literal["rank", "mean", "median", "rmse", "std", "fail_rate"]
