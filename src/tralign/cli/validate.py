"""``tralign validate``: check a data set before spending hours evaluating it.

Checks: the layout loads; every image the pairs use decodes (crops fit); image sizes are
consistent (map and live of a pair have the same size; the number of distinct sizes);
ground truth is complete (pairs with unknown gt are counted); pair ids are unique; and every
problem the loader reported (malformed ground-truth lines, missing images) with its path and
line. Exit status 0 when there are no errors, 1 otherwise (warnings alone do not fail).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from tralign.cli.app import app
from tralign.cli.common import LoaderName, Protocol, console, number_range
from tralign.datasets import Dataset, open_dataset
from tralign.errors import ConfigError, DataError
from tralign.evaluation.options import DEFAULT_MAX_PIXELS
from tralign.images import check_header_pixels, check_min_size
from tralign.images.io import megapixels
from tralign.types import ImageRef


@dataclass
class Validation:
    dataset: Dataset
    images: int = 0
    unreadable: list[str] = field(default_factory=list)
    sizes: Counter = field(default_factory=Counter)
    size_mismatches: list[str] = field(default_factory=list)
    missing_gt: int = 0
    duplicate_ids: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors


def validate_dataset(ds: Dataset, check_images: bool = True, max_pixels: int | None = DEFAULT_MAX_PIXELS) -> Validation:
    report = Validation(ds)
    for problem in ds.problems:
        (report.warnings if problem.is_warning else report.errors).append(str(problem))
    report.duplicate_ids = ds.duplicate_ids()
    report.errors += [f"duplicate pair id {i!r}" for i in report.duplicate_ids]
    if not ds.pairs:
        report.errors.append("no pairs to evaluate")
    report.missing_gt = sum(p.gt_shift is None for p in ds)
    if report.missing_gt == len(ds) and ds.pairs:
        report.warnings.append("no pair has ground truth: methods can run, but no error statistics")
    elif report.missing_gt:
        report.errors.append(f"ground truth incomplete: {report.missing_gt} of {len(ds)} pairs have none")
    if not check_images:
        return report
    shapes: dict[str, tuple[int, int] | None] = {}

    def shape_of(ref: ImageRef) -> tuple[int, int] | None:
        if ref.key not in shapes:
            try:
                # what evaluate refuses as input, validate reports; from the header first, as
                # evaluate does: a 0.9 MB PNG of 30000x30000 decodes to 900 MB
                check_header_pixels(ref.path, max_pixels)
                img = ref.load()
                check_min_size(img, ref.path)
                if max_pixels and img.shape[0] * img.shape[1] > max_pixels:
                    raise DataError(
                        f"image is {img.shape[1]}x{img.shape[0]} ({megapixels(img.shape[0] * img.shape[1])}), "
                        f"above the limit of {megapixels(max_pixels)} "
                        "(evaluate --max-pixels)",
                        path=ref.path,
                    )
            except DataError as err:
                report.unreadable.append(str(err))
                shapes[ref.key] = None
            else:
                shapes[ref.key] = (img.shape[1], img.shape[0])
                report.sizes[shapes[ref.key]] += 1
        return shapes[ref.key]

    for pair in ds:
        a, b = shape_of(pair.map_image), shape_of(pair.live_image)
        if a and b and a != b:
            report.size_mismatches.append(f"{pair.id}: map {a[0]}x{a[1]}, live {b[0]}x{b[1]}")
    report.images = len(shapes)
    report.errors += [f"unreadable image: {u}" for u in report.unreadable]
    report.errors += [f"map and live sizes differ: {m}" for m in report.size_mismatches]
    if len(report.sizes) > 1:
        listing = ", ".join(f"{w}x{h} ({n})" for (w, h), n in report.sizes.most_common(5))
        report.warnings.append(f"{len(report.sizes)} different image sizes: {listing}")
    return report


def print_report(report: Validation, max_lines: int = 20) -> None:
    ds = report.dataset
    table = Table(title=escape(f"{ds.name} ({ds.loader}, {ds.root})"), show_header=False)
    table.add_row("pairs", str(len(ds)))
    conditions = ", ".join(f"{c} ({n})" for c, n in sorted(Counter(p.condition for p in ds).items()))
    table.add_row("conditions", escape(conditions) or "-")
    table.add_row("images checked", str(report.images))
    table.add_row("unreadable images", str(len(report.unreadable)))
    table.add_row("image sizes", ", ".join(f"{w}x{h} ({n})" for (w, h), n in report.sizes.most_common(5)) or "-")
    table.add_row("pairs with ground truth", f"{len(ds) - report.missing_gt} of {len(ds)}")
    table.add_row("loader problems", str(len(ds.problems)))
    console.print(table)
    for kind, lines, style in (("error", report.errors, "red"), ("warning", report.warnings, "yellow")):
        for line in lines[:max_lines]:
            label = "" if f"{kind}:" in line else f"[{style}]{kind}:[/] "  # loader warnings already say so
            console.print(f"{label}{escape(line)}", highlight=False)
        if len(lines) > max_lines:
            console.print(f"[{style}]... and {len(lines) - max_lines} more {kind}s[/]")
    verdict = "[green]OK[/]" if report.ok else f"[red]{len(report.errors)} error(s)[/]"
    console.print(f"{escape(ds.name)}: {verdict}, {len(report.warnings)} warning(s)")


@app.command("validate")
def validate_command(
    datasets: list[Path] = typer.Argument(..., help="Data-set folders or manifest files."),
    loader: LoaderName = typer.Option(None, help="Layout (default: detect)."),
    protocol: Protocol = typer.Option(
        None,
        help="Pairing protocol: all-pairs, first-session or reference "
        "(evaluate's tracks, multi-experience and sequence, read the same images).",
    ),
    reference: str = typer.Option(None, help="Reference season/traversal/map prefix, as for evaluate."),
    include_uncertain: bool = typer.Option(False, help="Keep pairs tagged 'uncertain'."),
    images: bool = typer.Option(True, help="Decode every image (--no-images: only the layout and ground truth)."),
    # min=0: -1 printed all but the last problem, then "... and N+1 more" (and "1 more warnings" of none)
    max_lines: int = typer.Option(20, min=0, help="Most problems printed per kind."),
    max_pixels: float = typer.Option(
        24e6,
        "--max-pixels",
        min=0,
        callback=number_range(0),
        help="Report larger images (width x height), as evaluate with this --max-pixels refuses them; 0: no limit.",
    ),
) -> None:
    """Check that DATASET loads, its images are readable with consistent sizes and its ground truth is complete."""
    failed = False
    for path in datasets:
        try:
            ds = open_dataset(path, loader=loader, protocol=protocol, reference=reference, include_uncertain=include_uncertain)
        except (DataError, ConfigError) as err:  # this data set is unusable; check the others
            console.print(f"[red]error:[/] {escape(str(err))}", highlight=False)
            failed = True
            continue
        report = validate_dataset(ds, check_images=images, max_pixels=int(max_pixels) or None)
        print_report(report, max_lines=max_lines)
        failed |= not report.ok
    if failed:
        raise typer.Exit(1)
