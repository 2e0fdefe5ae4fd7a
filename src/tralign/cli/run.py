"""``tralign run``: run several experiment files, one run folder each."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from tralign.cli.app import app
from tralign.cli.common import console, rerun_changed_option
from tralign.cli.evaluate import exit_if_incomplete, run_experiment
from tralign.errors import ConfigError, TralignError
from tralign.evaluation.experiment import Experiment


@app.command("run")
def run_command(
    configs: list[Path] = typer.Argument(..., help="Experiment files (YAML), e.g. experiments/*.yaml."),
    limit: int = typer.Option(None, min=1, help="Only the first N pairs of each data set."),
    sample: int = typer.Option(None, min=1, help="Only N random pairs of each data set (with --seed)."),
    seed: int = typer.Option(None, help="Seed of --sample."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
    check: bool = typer.Option(False, "--check", help="Only read every file and build every method; run nothing."),
    # the refusal of a run whose data changed tells the user to add this flag: it has to exist here too
    rerun_changed: bool = rerun_changed_option("a run folder's results"),
) -> None:
    """Run every experiment file in turn. All files and method specs are checked before the first run;
    an input error in one run does not stop the others. The exit status is 1 if any run failed, else 3 if any
    pair was an input error or a loader left rows out (every result is saved all the same)."""
    from tralign.datasets.public import path_problem

    experiments = []
    for path in configs:
        experiment = Experiment.from_file(path).with_overrides(limit=limit, sample=sample, seed=seed)
        built = experiment.build_methods(path)
        # a set left partial by `tralign data get` passed --check and then failed on its first image
        unusable = [f"{spec.path}: {problem}" for spec in experiment.datasets if (problem := path_problem(spec.path))]
        if unusable:
            raise TralignError(f"{path}: {'; '.join(unusable)}")
        if experiment.severities is not None:  # a grid's folders clashed only once the files before it had run
            from tralign.cli.robustness import grid_folders

            try:
                grid_folders(experiment)
            except ConfigError as err:
                raise ConfigError(f"{path}: {err}") from None
        experiments.append((path, experiment, built))
    if check:
        console.print(f"{len(experiments)} experiment file(s) OK", markup=False)
        return
    failed, reports = [], []
    for path, experiment, built in experiments:
        console.rule(f"{path} -> {experiment.out}")
        try:
            if experiment.severities is not None:  # a robustness grid: one run folder per data set
                from tralign.cli.robustness import run_grid

                reports += run_grid(experiment, quiet=quiet, built=built, rerun_changed=rerun_changed)
            else:
                reports.append(run_experiment(experiment, quiet=quiet, built=built, rerun_changed=rerun_changed))
        except TralignError as err:
            console.print(f"[red]error:[/] {escape(str(path))}: {escape(str(err))}", highlight=False)
            failed.append(str(path))
    if failed:
        console.print(f"[red]{len(failed)} of {len(experiments)} experiment(s) failed:[/] {escape(str(', '.join(failed)))}")
        raise typer.Exit(1)
    exit_if_incomplete(reports)
