"""Regenerate the result tables of README.md from docs/results/*.json (the docs pages get theirs
at build time from docs/hooks.py, with the same code).

    python scripts/docs_tables.py           # rewrite README.md's tables in place
    python scripts/docs_tables.py --check   # exit 1 if README.md is not what the JSON says
    (a marker it cannot render, or a malformed one: the file and line on stderr, exit 2)
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _hooks():
    spec = importlib.util.spec_from_file_location("tralign_docs_hooks", REPO / "docs" / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="Only check that README.md is up to date.")
    parser.add_argument("files", nargs="*", type=Path, default=[REPO / "README.md"])
    args = parser.parse_args(argv)
    hooks = _hooks()
    stale = []
    for path in args.files:
        text = path.read_text()
        try:
            updated = hooks.replace_tables(text, docs=REPO / "docs", keep_end_marker=True)
        except hooks.TableError as err:  # the file and the marker's line, not a traceback
            print(f"{path}: {err}", file=sys.stderr)
            return 2
        if updated != text:
            stale.append(path)
            if not args.check:
                path.write_text(updated)
    if args.check and stale:
        print("out of date (run python scripts/docs_tables.py): " + ", ".join(map(str, stale)), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
