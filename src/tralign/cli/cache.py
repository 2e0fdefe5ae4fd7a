"""``tralign cache``: size and clearing of a ``--cache`` folder of prepared images."""

from __future__ import annotations

from pathlib import Path

import typer

from tralign.cli.app import app
from tralign.cli.common import console
from tralign.errors import ConfigError
from tralign.evaluation.cache import DiskCache

cache_app = typer.Typer(help="Inspect or clear a folder given to `tralign evaluate --cache`.", no_args_is_help=True)
app.add_typer(cache_app, name="cache")


def _folder(folder: Path) -> Path:
    """``folder``, refused unless it is one: a mistyped path was "total: 0 entries" or "cleared 0.0 MB", exit 0."""
    if not folder.exists():
        raise ConfigError(f"{folder}: no such cache folder")
    if not folder.is_dir():
        raise ConfigError(f"{folder}: is a file, not a cache folder")
    return folder


def _mb(n: int) -> str:
    return f"{n / 2**20:.1f} MB"


@cache_app.command("info")
def info_command(folder: Path = typer.Argument(..., help="The --cache folder.")) -> None:
    """Entries and size per method configuration."""
    rows = DiskCache(_folder(folder)).usage()
    total = sum(r["bytes"] for r in rows)
    for r in rows:
        config = r["config"]
        what = "/".join(str(config[k]) for k in ("detector", "descriptor", "n_features") if k in config) or r["class"]
        print(f"{r['config_hash']}  {r['entries']:7d} entries  {_mb(r['bytes']):>10s}  {what}")
    print(f"total: {sum(r['entries'] for r in rows)} entries, {_mb(total)} in {folder}")


@cache_app.command("clear")
def clear_command(folder: Path = typer.Argument(..., help="The --cache folder.")) -> None:
    """Remove every prepared image in FOLDER (other files are left alone)."""
    freed = DiskCache(_folder(folder)).clear()
    console.print(f"cleared {_mb(freed)} from {folder}", markup=False)
