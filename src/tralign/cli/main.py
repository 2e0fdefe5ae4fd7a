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
    own_process()  # this process is the command's: it may end without the interpreter's teardown
    try:
        app()
    except TralignError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    except OSError as err:  # the file system said no (disk full, read-only, a file where a folder should be)
        where = f"{err.filename}: " if err.filename else ""
        print(f"error: {where}{err.strerror or err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
