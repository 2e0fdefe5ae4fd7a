"""Entry point: imports every command module of ``tralign.cli`` so each registers itself."""

from __future__ import annotations

import importlib
import pkgutil
import sys
from typing import Any

import typer

import tralign.cli
from tralign.cli.app import app
from tralign.errors import TralignError

for _module in pkgutil.iter_modules(tralign.cli.__path__):
    if _module.name not in ("app", "main", "common"):
        importlib.import_module(f"tralign.cli.{_module.name}")


def help_defaults(command: Any) -> dict[str, Any]:
    """``--help`` off by default for ``command`` and each of its subcommands, as a click ``default_map``.

    typer 0.29 converts an option left unset (``None``) with a pydantic adapter, and building the
    first one imports pydantic (~0.15 s of every start); ``--help`` is the one option every command
    has. A default of ``False`` is a bool already, which typer passes through unconverted.
    """
    defaults: dict[str, Any] = {"help": False}
    for name, sub in getattr(command, "commands", {}).items():
        defaults[name] = help_defaults(sub)
    return defaults


def main() -> None:
    try:
        # typer.main.get_command(app)(...) is what app() runs (app's pretty exceptions are off)
        command = typer.main.get_command(app)
        command(default_map=help_defaults(command))
    except TralignError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:  # the file system said no (disk full, read-only, a file where a folder should be)
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
