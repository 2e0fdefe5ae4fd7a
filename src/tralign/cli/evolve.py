"""``tralign evolve``: evolve GRIEF comparisons on annotated pairs (see docs/grief.md)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from tralign.cli.app import app
from tralign.cli.common import SEED_MAX, command_line, console, number_range, say


@app.command("evolve")
def evolve_command(
    dataset: list[Path] = typer.Option(..., "--dataset", "-d", help="Annotated data set(s) to evolve on; repeat for several."),
    out: Path = typer.Option(
        ..., "--out", "-o", help="Folder: comparisons.txt (GRIEF format), training.json, fitness.csv, fitness.png, state.json."
    ),
    generations: int = typer.Option(50, min=0, help="Generations (each replaces the --replace lowest-rated comparisons)."),
    seed: int = typer.Option(0, min=0, max=SEED_MAX),  # numpy refuses a negative seed (a traceback)
    start: str = typer.Option(
        "brief", help="First population: brief (OpenCV's BRIEF pattern, as GRIEF), random, or a comparisons file."
    ),
    protocol: str = typer.Option("all-pairs", help="Which pairs of the data set to use (loader protocol)."),
    replace: int = typer.Option(10, min=1, max=256, help="Comparisons replaced per generation."),
    n_features: int = typer.Option(600, min=10, help="STAR keypoints per training image (by response)."),
    tolerance: float = typer.Option(
        20.0, callback=number_range(0, low_open=True), help="A match is correct when |dx - ground truth| < tolerance px."
    ),
    resume: bool = typer.Option(
        True, help="Continue from OUT/state.json when present; --no-resume starts over, replacing comparisons in OUT."
    ),
    threads: int = typer.Option(1, min=1, max=256, help="BLAS threads for the Hamming products."),
    condition_augment: str = typer.Option(
        "", help="Also train on each pair's live image rendered under these conditions (e.g. night,fog or all)."
    ),
    augment_severity: str = typer.Option("0.3:1.0", help="--condition-augment: severity drawn uniformly in LOW:HIGH."),
    augment_copies: int = typer.Option(2, min=1, help="--condition-augment: rendered pairs beside each training pair."),
) -> None:
    """Evolve GRIEF's 256 pixel-pair comparisons on annotated pairs into OUT (resumable, deterministic per seed)."""
    from tralign.evaluation.executors import pin_threads

    # set, not setdefault: with OMP_NUM_THREADS=1 in the environment --threads 2 ran one BLAS thread
    pin_threads(threads)
    from tralign.evolution import EvolveConfig, evolve
    from tralign.nn.augment import parse_augment

    augment = parse_augment(condition_augment, augment_severity, augment_copies).as_dict() if condition_augment else None
    cfg = EvolveConfig(
        datasets=[str(d.resolve()) for d in dataset], protocol=protocol, generations=generations, seed=seed, start=start,
        replace=replace, n_features=n_features, tolerance_px=tolerance, augment=augment,
    )  # fmt: skip
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("preparing training images", total=None)

        def progress(generation: int, total: int, stats: dict[str, float]) -> None:
            text = (
                f"generation {generation}/{total}: {stats['fitness']:.1f} correct matches/pair, "
                f"train fail {stats['train_fail_rate']:.3f}"
            )
            bar.update(task, description=text, completed=generation + 1, total=total + 1)

        info = evolve(cfg, out, command=command_line(), progress=progress, resume=resume, notify=say)
    best, first = info["best"], info["first"]
    console.print(
        f"evolved on {info['trained_on']} ({info['n_pairs']} pairs): best generation {info['best_generation']}, "
        f"{first['fitness']:.1f} -> {best['fitness']:.1f} correct matches per pair, "
        f"training failure rate {first['train_fail_rate']:.3f} -> {best['train_fail_rate']:.3f}",
        markup=False,
    )
    console.print(
        f"comparisons in {out / 'comparisons.txt'} (use star-grief:comparisons={out}); "
        f"do not evaluate them on {info['trained_on']}: that is their training data",
        markup=False,
    )
