"""``tralign list``: the registered methods, loaders and modifiers with their parameters.

Built-in methods are listed from their presets' metadata, without building them: listing
imports neither torch nor OpenCV. A bare factory (a plug-in's) declares nothing, so it is built.
"""

from __future__ import annotations

import json
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from tralign.cli.app import app
from tralign.datasets import LOADERS
from tralign.methods import METHODS


@app.command("list")
def list_command(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show every parameter of every method."),
    as_json: bool = typer.Option(False, "--json", help="Print methods and their parameters as JSON."),
) -> None:
    """List methods (with their parameters) and data-set loaders."""
    from tralign.methods import MODIFIERS

    configs = {name: _parameters(name) for name in METHODS.names()}
    if as_json:
        print(json.dumps({"methods": configs, "loaders": LOADERS.names(), "modifiers": MODIFIERS.names()}, indent=2, default=str))
        return
    console = Console(width=200)
    table = Table(title="methods (use NAME or NAME:key=value,... ; modifiers join with +)")
    table.add_column("name")
    table.add_column("description")
    table.add_column("parameters")
    for name, config in configs.items():
        if "unavailable" in config:
            table.add_row(
                f"[red]{name} (unavailable)[/]", METHODS.doc(name), f"[red]{config['unavailable'][:120]}[/]; run: {config['fix']}"
            )
            continue
        shown = {k: v for k, v in config.items() if k != "class"}
        text = ", ".join(f"{k}={v}" for k, v in shown.items())
        if not verbose and len(text) > 90:
            text = text[:87] + "..."
        table.add_row(name, METHODS.doc(name), text)
    console.print(table)
    unavailable = [n for n, c in configs.items() if "unavailable" in c]
    if unavailable:
        console.print(
            f"[red]{len(unavailable)} unavailable here[/] ({', '.join(unavailable)}): `tralign doctor` says what to install"
        )
    console.print("modifiers: " + (", ".join(MODIFIERS.names()) or "none"))
    for name in LOADERS.names():
        console.print(f"loader [bold]{name}[/]: {LOADERS.doc(name)}", highlight=False)


def _parameters(name: str) -> dict[str, Any]:
    """The parameters of method ``name`` and what its preset says beside them, or why it is unavailable here."""
    from tralign.cli.doctor import fix_for
    from tralign.methods import make_method

    preset = METHODS.get(name)
    try:
        preset.available()
        if preset.defaults is None:  # a bare factory: only building it tells its parameters
            return make_method(name).config()
        return {**preset.defaults, **(preset.info() if preset.info else {})}
    except Exception as err:  # an optional dependency may be missing
        return {"unavailable": str(err), "fix": fix_for(err) or "see `tralign doctor`"}
