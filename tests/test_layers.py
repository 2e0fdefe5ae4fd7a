"""The packages of src/tralign form one-way layers: a module imports only from its own package
or from a lower layer, and no two modules import each other at load time."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "tralign"

#: lowest first; the packages of one layer stand side by side and do not import each other.
#: ``tralign`` is the package's own ``__init__``: the ``tralign.align`` facade over ``api``.
LAYERS: list[set[str]] = [
    {"errors"},
    {"files"},
    {"registry"},
    {"images"},
    {"types"},
    {"datasets", "heatmaps"},
    {"nn"},
    {"methods"},
    {"evaluation", "evolution", "api"},
    {"tralign"},
    {"reporting", "nav"},
    {"cli"},
]
RANK = {part: rank for rank, layer in enumerate(LAYERS) for part in layer}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def part_of(module: str) -> str:
    """The layer unit of a module: its first package below ``tralign`` (``tralign`` for the root)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "tralign"


def _type_checking_block(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports(path: Path, source: str | None = None) -> list[tuple[str, int, bool]]:
    """``(module, line, at load time)`` of every tralign import in ``path`` (or in ``source``, as
    if it were that file); ``at load time`` is False inside a function or ``if TYPE_CHECKING:``."""
    module = module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, at_load: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, at_load) for a in child.names if a.name.split(".")[0] == "tralign")
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")[: len(package.split(".")) - child.level + 1]
                    target = ".".join([*base, child.module] if child.module else base)
                else:
                    target = child.module or ""
                if target.split(".")[0] == "tralign":
                    found.append((target, child.lineno, at_load))
                    # ``from tralign.x import y`` may name the submodule tralign.x.y
                    found.extend(
                        (f"{target}.{a.name}", child.lineno, at_load) for a in child.names if _is_module(f"{target}.{a.name}")
                    )
            inner = at_load and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            visit(child, inner and not _type_checking_block(child))

    visit(ast.parse(path.read_text() if source is None else source), True)
    return found


def _is_module(name: str) -> bool:
    base = SRC.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def test_every_package_has_a_layer():
    assert {part_of(m) for m in MODULES} <= set(RANK), sorted({part_of(m) for m in MODULES} - set(RANK))


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_go_down_the_layers(module):
    here = part_of(module)
    upward = [
        f"line {line}: {target} ({part_of(target)} is {'beside' if RANK[part_of(target)] == RANK[here] else 'above'} {here})"
        for target, line, _ in imports(MODULES[module])
        if part_of(target) != here and RANK[part_of(target)] >= RANK[here]
    ]
    assert not upward, f"{module} imports upward or sideways:\n" + "\n".join(upward)


def test_no_import_circle_at_load_time():
    graph = {m: {t for t, _, at_load in imports(p) if at_load and t in MODULES and t != m} for m, p in MODULES.items()}
    state: dict[str, int] = {}
    circles: list[str] = []

    def walk(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                circles.append(" -> ".join([*path[path.index(nxt) :], nxt]))
            elif nxt not in state:
                walk(nxt, [*path, nxt])
        state[node] = 2

    for start in sorted(graph):
        if start not in state:
            walk(start, [start])
    assert not circles, "import circles:\n" + "\n".join(circles)


def test_the_checker_sees_upward_lazy_and_type_only_imports():
    source = (
        "from typing import TYPE_CHECKING\n"
        "import tralign.evaluation.metrics\n"
        "if TYPE_CHECKING:\n"
        "    from tralign.reporting import figures\n"
        "def f():\n"
        "    from ..cli import main\n"
    )
    found = imports(PACKAGE / "methods" / "base.py", source)
    assert found == [
        ("tralign.evaluation.metrics", 2, True),
        ("tralign.reporting", 4, False),
        ("tralign.reporting.figures", 4, False),
        ("tralign.cli", 6, False),
        ("tralign.cli.main", 6, False),
    ]
    assert all(RANK[part_of(t)] > RANK["methods"] for t, _, _ in found)
