"""``tralign robustness``: the robustness benchmark (every condition x severity x method), its
summary and the physical meaning of each severity."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.markup import escape

from tralign.cli.app import app
from tralign.cli.common import (
    CLUSTER_OPTION,
    RESAMPLES_OPTION,
    ClusterName,
    ConditionName,
    LoaderName,
    Protocol,
    check_cluster,
    console,
    number_range,
    rerun_changed_option,
)
from tralign.cli.evaluate import exit_if_incomplete, run_experiment
from tralign.errors import ConfigError, TralignError
from tralign.evaluation.experiment import DatasetSpec, Experiment
from tralign.evaluation.options import ExecutionOptions
from tralign.evaluation.protocol import DEFAULT_SEVERITIES, DEFAULT_THRESHOLD, THRESHOLD_HELP

if TYPE_CHECKING:
    from tralign.evaluation.runner import RunReport

robustness_app = typer.Typer(
    help="The robustness benchmark: every data set x synthetic condition x severity x method, one run folder per data set.",
    no_args_is_help=True,
)
app.add_typer(robustness_app, name="robustness")

SUMMARY_NAME = "robustness.json"


def folder_name(spec: DatasetSpec) -> str:
    """The run folder of one data set under the benchmark's --out: its name, or its path's last part."""
    return spec.name or (spec.path.stem if spec.path.is_file() else spec.path.name) or "dataset"


@robustness_app.command("run")
def run_command(
    datasets: list[Path] = typer.Argument(None, help="Data-set folders or manifest files."),
    method: list[str] = typer.Option([], "--method", "-m", help="Method spec; repeat for several."),
    out: Path = typer.Option(None, "--out", "-o", help="Folder of the run folders: OUT/<data set>/ (re-running resumes)."),
    config: Path = typer.Option(
        None, "--config", "-c", help="Experiment file with severities: (e.g. experiments/robustness.yaml) instead of the flags."
    ),
    condition: list[ConditionName] = typer.Option(
        [], "--condition", help="Conditions of the grid; repeat (default: all six and clean; name clean to keep it)."
    ),
    severity: list[float] = typer.Option([], "--severity", help="Severities in (0, 1]; repeat (default 0.3, 0.6, 0.9)."),
    condition_seed: int = typer.Option(None, help="Seed of the renditions (per pair, deterministic; default 0)."),
    protocol: Protocol = typer.Option(
        None, help="grief-places: all-pairs | first-session; grief-seasons: reference | all-pairs."
    ),
    loader: LoaderName = typer.Option(None, help="Data-set layout (default: detect)."),
    limit: int = typer.Option(None, min=1, help="Only the first N pairs of each data set (their renditions in every cell)."),
    sample: int = typer.Option(
        None, min=1, help="Only N pairs of each data set drawn at random with --seed (their renditions in every cell)."
    ),
    seed: int = typer.Option(None, help="Seed of --sample (default 0)."),
    threads: int = typer.Option(None, min=1, help="Threads per worker (default 1)."),
    jobs: int = typer.Option(None, "--jobs", "-j", min=1, help="Worker processes (default 1)."),
    cache: Path = typer.Option(None, "--cache", help="Keep prepared images in this folder (see tralign evaluate --cache)."),
    summary: bool = typer.Option(True, "--summary/--no-summary", help=f"Write OUT/<data set>/{SUMMARY_NAME} at the end."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help=THRESHOLD_HELP + " Of the summary."),
    resamples: int = RESAMPLES_OPTION,
    cluster: ClusterName = CLUSTER_OPTION,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    rerun_changed: bool = rerun_changed_option("results in OUT/<data set>"),
) -> None:
    """Evaluate every METHOD on every DATASET under every condition x severity (and clean), one
    resumable run folder per data set (OUT/<name>), then write each folder's robustness summary."""
    check_cluster(cluster)
    if config is not None:
        # --condition-seed too: with a file it was silently ignored, the renditions those of the file's seed
        if datasets or method or condition or severity or condition_seed is not None or protocol or loader:
            raise ConfigError(
                "give data sets, methods, conditions, severities and the condition seed either in --config or as flags, not both"
            )
        experiment = Experiment.from_file(config)
        if experiment.severities is None:  # a plain experiment file: the default grid
            experiment = replace(experiment, severities=list(DEFAULT_SEVERITIES))
    else:
        if not datasets or not method or out is None:
            raise typer.BadParameter("name data sets, at least one --method and --out (or an experiment file with --config)")
        from tralign.evaluation.robustness import Grid

        Grid.of([c.value for c in condition], severity)  # a flag's error as it is, before an experiment names its source
        experiment = Experiment(
            datasets=[DatasetSpec(path=p, loader=loader, protocol=protocol) for p in datasets],
            methods=list(method),
            out=out,
            conditions=[c.value for c in condition],
            severities=list(severity) or list(DEFAULT_SEVERITIES),
            condition_seed=condition_seed or 0,
        )
    experiment = experiment.with_overrides(out=out, limit=limit, sample=sample, seed=seed, threads=threads, jobs=jobs)
    experiment.validate("robustness")
    reports = run_grid(
        experiment,
        quiet=quiet,
        options=experiment.execution(cache_dir=cache),
        summary=summary,
        threshold=threshold,
        resamples=resamples,
        cluster=cluster,
        rerun_changed=rerun_changed,
        source=config,
    )
    exit_if_incomplete(reports)


def run_grid(
    experiment: Experiment,
    quiet: bool = False,
    built: dict | None = None,
    options: ExecutionOptions | None = None,
    summary: bool = True,
    threshold: float = DEFAULT_THRESHOLD,
    resamples: int = 999,
    cluster: str = "auto",
    rerun_changed: bool = False,
    source: Path | None = None,
) -> list[RunReport]:
    """Run an experiment with ``severities`` as the benchmark does: each data set in its own run
    folder OUT/<name>, then (with ``summary``) that folder's robustness summary. ``tralign run``
    calls it for such an experiment file too. Returns each folder's run report. ``rerun_changed``:
    as ``tralign evaluate --rerun-changed``."""
    if summary:  # checked once the grid had run: hours of CPU, then "no robustness summary" and exit 0
        from tralign.evaluation.metrics import check_threshold

        check_threshold(threshold)
    folders = grid_folders(experiment)
    built = built or experiment.build_methods(source)  # source: the experiment file a bad spec came from
    # every data set before the first runs: a missing second one was found only after the first's whole grid
    missing = [str(spec.path) for spec in experiment.datasets if not spec.path.exists()]
    if missing:
        raise TralignError(f"data set not found: {', '.join(missing)}")
    reports = []
    for spec, folder in zip(experiment.datasets, folders, strict=True):
        one = replace(experiment, datasets=[spec], out=folder)
        console.rule(f"{spec.path} -> {one.out}")
        reports.append(run_experiment(one, options, quiet=quiet, built=built, rerun_changed=rerun_changed))
        if summary:
            try:
                write_summary(one.out, threshold=threshold, n_resamples=resamples, cluster=cluster)
            except TralignError as err:  # e.g. a grid without clean pairs: the results are kept all the same
                console.print(f"[yellow]no robustness summary:[/] {escape(str(err))}", highlight=False)
    return reports


def grid_folders(experiment: Experiment) -> list[Path]:
    """The run folder (OUT/<name>) of each data set of a grid; a ConfigError when two would share one.

    An OUT that is a run folder itself is where the ``experiment.yaml`` of a grid's folder points
    (``out: OUT/<name>``, that one data set): the folder is resumed in place. Any other grid into a
    run folder is refused: it would nest run folders (everything computed again, one level down).
    """
    names = [folder_name(spec) for spec in experiment.datasets]
    if len(set(names)) != len(names):
        raise ConfigError(f"two data sets would share a run folder under {experiment.out}: name them (datasets: - name: ...)")
    if (experiment.out / "meta.json").is_file():
        if names == [experiment.out.name]:
            return [experiment.out]
        raise ConfigError(
            f"{experiment.out} is a run folder itself (it has meta.json): give the folder that holds the run folders "
            "as --out (the benchmark writes OUT/<data set>)"
        )
    return [experiment.out / name for name in names]


def write_summary(
    run_dir: Path,
    threshold: float,
    n_resamples: int,
    cluster: str,
    to: Path | None = None,
    methods: list[str] | None = None,
    paired: bool = False,
) -> Path:
    from tralign.evaluation.robustness_summary import summarize_run

    result = summarize_run(
        run_dir, threshold=threshold, n_resamples=n_resamples, cluster=cluster, methods=methods or (), paired=paired
    )
    path = to or run_dir / SUMMARY_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    from tralign.files import atomic_write

    # whole or not at all: a kill while writing left a truncated summary that report then refused
    atomic_write(path, (json.dumps(result, indent=1) + "\n").encode())
    _print_ratios(result)
    console.print(f"robustness summary written to {path}", markup=False)
    return path


def _print_ratios(result: dict) -> None:
    import pandas as pd

    from tralign.evaluation.robustness_summary import RobustnessSummary
    from tralign.reporting.output import render
    from tralign.reporting.robustness_report import ratio_tables

    summary = RobustnessSummary(pd.DataFrame(result["cells"]), pd.DataFrame(result["ratios"]), result["threshold"])
    for table in ratio_tables(summary):
        console.print(render(table, "table"))


@robustness_app.command("summary")
def summary_command(
    run_dir: Path = typer.Argument(..., help="A run folder of `tralign robustness run` (OUT/<data set>)."),
    json_out: Path = typer.Option(None, "--json", help=f"Write the summary here (default RUN_DIR/{SUMMARY_NAME})."),
    threshold: float = typer.Option(DEFAULT_THRESHOLD, help=THRESHOLD_HELP),
    resamples: int = RESAMPLES_OPTION,
    cluster: ClusterName = CLUSTER_OPTION,
    method: list[str] = typer.Option([], "--method", "-m", help="Only these methods, in this order (default: all)."),
    paired: bool = typer.Option(
        False, "--paired", help="Only the pairs every method was evaluated on (a --sample run beside a full one)."
    ),
) -> None:
    """The robustness table (fail %, median, AURC per cell, bootstrap intervals) and ratios of a run, as JSON."""
    check_cluster(cluster)
    path = write_summary(
        run_dir, threshold=threshold, n_resamples=resamples, cluster=cluster, to=json_out, methods=method, paired=paired
    )
    print(path)


# module level: ruff's B008 reads a call inside a list option's default as one
_UNIT_RANGE = number_range(0, 1)


@robustness_app.command("parameters")
def parameters_command(
    severity: list[float] = typer.Option(
        [], "--severity", callback=_UNIT_RANGE, help="Severities in [0, 1] (default 0.3, 0.6, 0.9)."
    ),
    json_out: Path = typer.Option(None, "--json", help="Write the table as JSON here (for docs/results/)."),
) -> None:
    """What each severity means physically (stops, electrons, px, visibility, JPEG quality), from the renderers' parameters."""
    from tralign.images.condition_params import physical_table

    rows = physical_table(severity or DEFAULT_SEVERITIES)
    if json_out is not None:
        json_out.write_text(json.dumps({"kind": "tralign-condition-parameters", "rows": rows}, indent=1) + "\n")
        console.print(f"written to {json_out}", markup=False)
        return
    for row in rows:
        values = "  ".join(f"s={k}: {v:g}" for k, v in row["values"].items())
        print(f"{row['condition']:12s} {row['quantity']} [{row['unit']}]  {values}")
