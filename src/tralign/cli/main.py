"""Entry point: imports every command module of ``tralign.cli`` so each registers itself."""

from __future__ import annotations

import codecs
import importlib
import io
import pkgutil
import sys
import unicodedata
from typing import Any

import typer

import tralign.cli
from tralign.cli.app import app
from tralign.cli.lifecycle import own_process
from tralign.errors import TralignError

for _module in pkgutil.iter_modules(tralign.cli.__path__):
    if _module.name not in ("app", "main", "common", "lifecycle"):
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


#: what an output stream that cannot encode them writes for the characters tables and messages use
STAND_INS = {"×": "x", "…": "...", "→": "->", "←": "<-", "±": "+/-", "≤": "<=", "≥": ">=", "−": "-", "–": "-", "—": "-"}
STAND_IN_ERRORS = "tralign-stand-in"


def _stand_in(err: UnicodeError) -> tuple[str | bytes, int]:
    """A codec error handler: ASCII for what the stream's encoding cannot hold (box drawing as
    ``-``, ``|`` and ``+``, ``×`` as ``x``), ``?`` for anything else; the original byte for a
    file name's undecodable byte, as ``surrogateescape`` (a C locale's default) writes it."""
    if not isinstance(err, UnicodeEncodeError):
        raise err
    ch = err.object[err.start]
    name = unicodedata.name(ch, "")
    if "\udc80" <= ch <= "\udcff":
        return bytes([ord(ch) - 0xDC00]), err.start + 1
    if ch in STAND_INS:
        return STAND_INS[ch], err.start + 1
    if name.startswith("BOX DRAWINGS"):
        across = any(word in name for word in ("HORIZONTAL", "LEFT", "RIGHT"))
        along = any(word in name for word in ("VERTICAL", "UP", "DOWN"))
        return ("+" if across and along else "-" if across else "|"), err.start + 1
    return "?", err.start + 1


codecs.register_error(STAND_IN_ERRORS, _stand_in)


def tolerant_output() -> None:
    """Let stdout and stderr write a stand-in for what their encoding cannot hold. Under an ASCII
    or Latin-1 locale (``LC_ALL=C`` without Python's UTF-8 mode, ``PYTHONIOENCODING=ascii``) the
    ``print`` of a summary, compare or nav table and ``evaluate --help`` raised UnicodeEncodeError
    (a traceback, exit 1) at the first box-drawing character, ``×`` or ``…``."""
    for stream in (sys.stdout, sys.stderr):
        encoding = getattr(stream, "encoding", None)
        if not isinstance(stream, io.TextIOWrapper) or not encoding:
            continue
        try:
            utf = codecs.lookup(encoding).name.startswith("utf")
        except LookupError:
            continue
        # strict, or a C locale's surrogateescape (which raises on all but a file name's bytes);
        # stderr's backslashreplace already never raises
        if not utf and stream.errors in ("strict", "surrogateescape"):
            stream.reconfigure(errors=STAND_IN_ERRORS)


def main() -> None:
    """Run the command line of ``sys.argv`` (errors as one line on stderr, exit status 2)."""
    tolerant_output()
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


def program() -> None:
    """The ``tralign`` program (its console script, ``python -m tralign.cli.main``): :func:`main`
    in a process of its own, which a command may end without the interpreter's teardown
    (:mod:`tralign.cli.lifecycle`). A caller of :func:`main` inside its own process (a test)
    keeps that process as it is."""
    own_process()
    main()


if __name__ == "__main__":
    program()
