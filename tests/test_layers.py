"""The import contract: layers point one way, and no two modules import each other.

``protocol`` <- ``runtime`` <- ``devices`` <- ``host`` and ``das_emulator`` (neither imports
the other) <- the command lines and ``bench``; ``runtime`` (event-loop runner, GC guard,
packet-size options, the one plug-in registry that the device families use too) sits on
``protocol`` for every side. ``protocol`` is sans-I/O: no asyncio, no argparse.
Every import counts: a lazy one inside a function, and one under ``if TYPE_CHECKING:`` (a
type-only cycle is still two modules that cannot be understood apart).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "runtime", "devices", "host", "das_emulator", "bench")

#: package -> the project packages it may import (itself always)
ALLOWED: dict[str, set[str]] = {
    "protocol": set(),
    "runtime": {"protocol"},
    "devices": {"protocol", "runtime"},
    "host": {"protocol", "runtime", "devices"},
    "das_emulator": {"protocol", "runtime", "devices"},
    "bench": {"protocol", "runtime", "devices", "host", "das_emulator"},
}
#: standard-library modules a package must not import at all
FORBIDDEN_STDLIB: dict[str, set[str]] = {"protocol": {"asyncio", "argparse", "socket"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """Absolute names of every module imported anywhere in the file."""
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")
                keep = len(parts) - node.level + (1 if is_package else 0)
                base = ".".join([*parts[:keep], base] if base else parts[:keep])
            found.add(base)
            for alias in node.names:  # ``from pkg import module``
                found.add(f"{base}.{alias.name}")
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _project_modules() -> dict[str, tuple[Path, set[str]]]:
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = _module_name(path)
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            modules[name] = (path, _imports(tree, name, path.name == "__init__.py"))
    return modules


MODULES = _project_modules()


def _project_target(name: str) -> str | None:
    """The project module an imported name refers to (longest known prefix), or None."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in MODULES:
            return candidate
    return None


def test_every_package_was_scanned():
    for package in PACKAGES:
        assert package in MODULES, package
    assert len(MODULES) > 50


@pytest.mark.parametrize("module", sorted(MODULES))
def test_layers_point_one_way(module):
    path, imports = MODULES[module]
    package = module.split(".")[0]
    allowed = ALLOWED[package] | {package}
    bad = sorted(
        name
        for name in imports
        if name.split(".")[0] in ALLOWED and name.split(".")[0] not in allowed
    )
    assert not bad, (
        f"{path.relative_to(ROOT)} imports {bad}; {package} may import {sorted(allowed)}"
    )
    forbidden = sorted(n for n in imports if n.split(".")[0] in FORBIDDEN_STDLIB.get(package, ()))
    assert not forbidden, f"{path.relative_to(ROOT)} imports {forbidden}"


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for module, (_path, imports) in MODULES.items():
        targets = {_project_target(n) for n in imports}
        # importing a package's submodule also runs the package's __init__: not an edge worth
        # counting here, since __init__ files only re-export
        graph[module] = {t for t in targets if t is not None and t != module}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_no_import_cycles_between_modules():
    graph = _graph()
    # a package's __init__ re-exporting its own submodules is not a cycle of logic
    for module in graph:
        graph[module] = {t for t in graph[module] if MODULES[t][0].name != "__init__.py"}
    assert _cycles(graph) == []


def test_the_checker_sees_a_violation():
    """The scan is not vacuous: a made-up module that breaks the rules is caught."""
    tree = ast.parse(
        "import asyncio\nif TYPE_CHECKING:\n    from host.session import X\nfrom . import sibling\n"
    )
    found = _imports(tree, "das_emulator.board", False)
    assert {"asyncio", "host.session", "das_emulator.sibling"} <= found
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
