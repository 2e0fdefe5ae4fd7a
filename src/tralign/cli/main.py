"""Entry point: imports every command module of ``tralign.cli`` so each registers itself."""

from __future__ import annotations

import importlib
import pkgutil
import sys

import tralign.cli
from tralign.cli.app import app
from tralign.cli.lifecycle import own_process
from tralign.errors import TralignError

for _module in pkgutil.iter_modules(tralign.cli.__path__):
    if _module.name not in ("app", "main", "common", "lifecycle"):
        importlib.import_module(f"tralign.cli.{_module.name}")


def main() -> None:
    """Run the command line of ``sys.argv`` (errors as one line on stderr, exit status 2)."""
    try:
        app()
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
