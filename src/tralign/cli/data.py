"""``tralign data list`` / ``tralign data get``: the public GRIEF sets, fetched and verified."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.markup import escape

from tralign.cli.app import app
from tralign.cli.common import console
from tralign.errors import TralignError

if TYPE_CHECKING:
    from tralign.datasets.public import Manifest, RemoteFile

data_app = typer.Typer(
    help="The public GRIEF image sets (Michigan, Planetarium, Stromovka): list them, download and verify them.",
    no_args_is_help=True,
)
app.add_typer(data_app, name="data")

MANIFEST_OPTION = typer.Option(
    None,
    "--manifest",
    help="Checksum manifest to use instead of the one shipped with tralign (set, path, size, git blob SHA-1 per "
    "line; e.g. for a mirror of other files).",
)
TO_OPTION = typer.Option(None, "--to", help="Folder the sets go to (default: $TRALIGN_DATA, else the user data folder).")


def _manifest(path: Path | None) -> Manifest:
    from tralign.datasets.public import GRIEF_MANIFEST, read_manifest

    return read_manifest(path or GRIEF_MANIFEST)


def _state(files: Sequence[RemoteFile], root: Path) -> str:
    present = sum((root / f.local).is_file() and (root / f.local).stat().st_size == f.size for f in files)
    if present == len(files):
        return "downloaded"
    return f"{present} of {len(files)} files" if present else "not downloaded"


@data_app.command("list")
def list_command(manifest: Path = MANIFEST_OPTION, to: Path = TO_OPTION) -> None:
    """The sets that `tralign data get` fetches, their size and whether they are already in --to (or the
    default folder, which the title names)."""
    from rich.console import Console
    from rich.table import Table

    from tralign.datasets.public import PUBLIC_SETS, download_dir
    from tralign.reporting.terminal import output_width

    found = _manifest(manifest)
    dest = to or download_dir()
    table = Table(title=escape(f"public data sets (gestom/GRIEF at {found.commit or 'no commit named'}) -> {dest}"))
    for column in ("name", "files", "MB", "there", "what"):  # "there": in the folder of the title
        table.add_column(column, justify="right" if column in ("files", "MB") else "left", overflow="fold")
    for name in found.names():
        files = found.files_of(name)
        what = PUBLIC_SETS[name].what if name in PUBLIC_SETS else ""
        table.add_row(name, str(len(files)), f"{sum(f.size for f in files) / 1e6:.1f}", _state(files, dest / name), what)
    # the listing is this command's output, as `tralign list`'s is: on stdout, so that `| grep` sees it
    out = Console(width=output_width() or 160)
    out.print(table)
    out.print("get one: tralign data get NAME  (files verified against their git blob SHA-1; re-running resumes)")


@data_app.command("get")
def get_command(
    names: list[str] = typer.Argument(..., help="Set(s) to fetch (see `tralign data list`)."),
    to: Path = TO_OPTION,
    base_url: str = typer.Option(
        None,
        "--base-url",
        help="Fetch each file from URL/<path in the repository> (a mirror); default: the repository's raw files "
        "at the manifest's commit, over HTTPS.",
    ),
    manifest: Path = MANIFEST_OPTION,
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Download set(s) into --to/NAME, every file checked against the manifest's size and git blob SHA-1.

    Files already there and verified are skipped; partial files resume; a corrupt file is deleted
    and fetched again. The layout is the one `tralign evaluate` reads (GRIEF's)."""
    from rich.progress import BarColumn, DownloadColumn, Progress, TaskID, TextColumn, TimeRemainingColumn, TransferSpeedColumn

    from tralign.datasets.fetch import get_dataset
    from tralign.datasets.public import PUBLIC_SETS, data_root, download_dir

    found = _manifest(manifest)
    dest = to or download_dir()
    files = {name: found.files_of(name) for name in dict.fromkeys(names)}  # unknown names fail before any download
    failed: list[str] = []
    untried = 0
    columns = (TextColumn("{task.description}"), BarColumn(), DownloadColumn(), TransferSpeedColumn(), TimeRemainingColumn())
    for name, members in files.items():
        with Progress(*columns, console=console, disable=quiet, transient=False) as bar:
            task = bar.add_task(f"{name}: {len(members)} files", total=sum(f.size for f in members))

            def advance(n: int, bar: Progress = bar, task: TaskID = task) -> None:
                bar.advance(task, n)

            try:
                report = get_dataset(found, name, dest, base_url, advance=advance)
            except KeyboardInterrupt:
                partial = escape(str(dest / name))
                console.print(
                    f"[yellow]interrupted[/]: {escape(name)} stays partial in {partial}; the same command resumes", soft_wrap=True
                )
                raise typer.Exit(130) from None
        where = dest / name
        console.print(
            f"{name}: {report.fetched} fetched ({report.resumed} resumed), {report.skipped} already there and verified, "
            f"{len(report.failed)} failed{f', {report.not_tried} not tried' if report.not_tried else ''} -> {where}",
            highlight=False,
            soft_wrap=True,
        )
        for path in report.refetched:
            console.print(f"[yellow]replaced a corrupt or partial copy:[/] {escape(str(path))}", highlight=False, soft_wrap=True)
        for line in report.failed:
            console.print(f"[red]not fetched:[/] {escape(str(line))}", highlight=False, soft_wrap=True)
        if report.stopped:
            console.print(f"[red]stopped:[/] {escape(str(report.stopped))}", highlight=False, soft_wrap=True)
        failed += report.failed
        untried += report.not_tried
        if not report.failed and not report.not_tried:
            options = PUBLIC_SETS[name].evaluate + " " if name in PUBLIC_SETS and PUBLIC_SETS[name].evaluate else ""
            console.print(
                f"  evaluate it: tralign evaluate {where} {options}-m grief-star-brief -o runs/{name}",
                highlight=False,
                soft_wrap=True,
                markup=False,
            )
    if failed or untried:
        raise TralignError(f"{len(failed) + untried} file(s) not fetched (listed above); run the same command again to resume")
    if data_root().resolve() != dest.resolve():
        console.print(
            f"tests and experiment files (${{TRALIGN_DATA}}) find them with: export TRALIGN_DATA={dest.resolve()}",
            markup=False,
            soft_wrap=True,
        )
