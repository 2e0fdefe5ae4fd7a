"""The ``tralign`` command-line application; each command lives in its own module here."""

import typer

app = typer.Typer(
    help="Image alignment for visual teach-and-repeat navigation, and its honest evaluation. "
    "Shifts are x_live - x_map in pixels.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
