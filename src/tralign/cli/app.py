"""The ``tralign`` command-line application; each command lives in its own module here."""

import typer

app = typer.Typer(
    help="Image alignment for visual teach-and-repeat navigation, and its honest evaluation. "
    "Shifts are x_live - x_map in pixels.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def installed_version() -> str:
    """tralign's version from its package metadata (what pip installed); a source tree that is
    only on ``PYTHONPATH`` has none, and says the version its code declares."""
    from importlib import metadata

    try:
        return metadata.version("tralign")
    except metadata.PackageNotFoundError:
        from tralign import __version__

        return f"{__version__} (not installed: {__import__('tralign').__file__})"


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"tralign {installed_version()}")
        raise typer.Exit()


@app.callback()
def _options(
    # a default of False, not None: typer converts an unset option through pydantic (its import is slow)
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print tralign's version and exit."
    ),
) -> None:
    """Image alignment for visual teach-and-repeat navigation."""
