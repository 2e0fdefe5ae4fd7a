"""``tralign list``: the registered methods, loaders and modifiers with their parameters.

Built-in methods are listed from their presets' metadata, without building them: listing
imports neither torch nor OpenCV. A bare factory (a plug-in's) declares nothing, so it is built.
"""

from __future__ import annotations

import json
import re
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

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
    from tralign.reporting.terminal import output_width

    console = Console(width=output_width() or 160)
    console.print(methods_table(configs, {name: METHODS.doc(name) for name in configs}, verbose))
    if not verbose:
        console.print("+N more: N more parameters; `tralign list -v` shows them all")
    unavailable = [n for n, c in configs.items() if "unavailable" in c]
    if unavailable:
        console.print(
            f"[red]{len(unavailable)} unavailable here[/] ({', '.join(unavailable)}): `tralign doctor` says what to install"
        )
    for name in MODIFIERS.names():
        console.print(f"modifier [bold]+{escape(str(name))}[/]: {escape(str(plain_doc(MODIFIERS.doc(name))))}", highlight=False)
    for name in LOADERS.names():
        console.print(f"loader [bold]{escape(str(name))}[/]: {escape(str(plain_doc(LOADERS.doc(name))))}", highlight=False)


# --- rendering ---------------------------------------------------------------------------

#: how long the parameters of one method may get without --verbose
PARAMETERS_SHOWN = 90


def plain_doc(text: str) -> str:
    """A docstring line without reStructuredText markup: ``code``, :class:`x` and `x` become plain text."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return re.sub(r"`{1,2}([^`]+)`{1,2}", r"\1", text)


def format_value(value: Any) -> str:
    """A parameter value as a method spec writes it: members of a fusion as ``a|b|c``, lists comma-joined."""
    if isinstance(value, dict):
        return "|".join(map(str, value))
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value))
    return str(value)


def format_parameters(config: dict[str, Any], limit: int | None = PARAMETERS_SHOWN) -> str:
    """``key=value, ...`` of whole parameters up to ``limit`` characters, then how many more (never cut inside one)."""
    items = [f"{k}={format_value(v)}" for k, v in config.items() if k != "class"]
    shown: list[str] = []
    for item in items:
        if limit is not None and shown and len(", ".join([*shown, item])) > limit:
            break
        shown.append(item)
    more = len(items) - len(shown)
    return ", ".join(shown) + (f" +{more} more" if more else "")


def distinct_descriptions(docs: dict[str, str], configs: dict[str, dict[str, Any]]) -> dict[str, str]:
    """Each method's description; methods that share one get the parameters they differ in appended,
    so that no two lines of ``tralign list`` read the same (grief-sift and grief-usift differ in ``upright``)."""
    out = {name: plain_doc(doc) for name, doc in docs.items()}
    groups: dict[str, list[str]] = {}
    for name, doc in out.items():
        groups.setdefault(doc, []).append(name)
    for doc, names in groups.items():
        if len(names) < 2 or not doc:
            continue
        keys = sorted({k for n in names for k in configs[n]} - {"class"})
        differing = [k for k in keys if len({json.dumps(configs[n].get(k), default=str) for n in names}) > 1]
        order = list(configs[names[0]])  # the parameters' own order: the telling ones (detector, upright...) come first
        differing.sort(key=lambda k: order.index(k) if k in order else len(order))
        for name in names:
            said = [f"{k}={format_value(configs[name].get(k))}" for k in differing[:3]]
            out[name] = f"{doc} ({', '.join(said)}{f' +{len(differing) - 3} more' if len(differing) > 3 else ''})"
    return out


def methods_table(configs: dict[str, dict[str, Any]], docs: dict[str, str], verbose: bool = False) -> Table:
    """The methods as a rich table: names never break, descriptions and parameters wrap between words."""
    table = Table(title="methods (use NAME or NAME:key=value,... ; modifiers join with +)")
    table.add_column("name", no_wrap=True)
    table.add_column("description", ratio=1, overflow="fold")
    table.add_column("parameters", ratio=1, overflow="fold")  # a long member list breaks rather than being cut
    available = {n: c for n, c in configs.items() if "unavailable" not in c}
    descriptions = {
        **{n: plain_doc(docs[n]) for n in configs},
        **distinct_descriptions({n: docs[n] for n in available}, available),
    }
    for name, config in configs.items():
        if "unavailable" in config:
            table.add_row(
                Text(f"{name} (unavailable)", style="red"),
                Text(descriptions[name]),
                Text(f"{config['unavailable']}; run: {config['fix']}", style="red"),
            )
            continue
        table.add_row(name, Text(descriptions[name]), Text(format_parameters(config, None if verbose else PARAMETERS_SHOWN)))
    return table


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
