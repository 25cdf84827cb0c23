"""The package's layout rules, read from the source: no import circle between its modules,
and click imported only by the command line."""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict[str, Path]:
    """Every module of the installed package by its dotted name, from pyproject's
    ``package-dir`` mapping (``archipel.shared = shared``, ...)."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    modules: dict[str, Path] = {}
    for package, folder in config["tool"]["setuptools"]["package-dir"].items():
        base = ROOT / folder
        for path in base.rglob("*.py"):
            parts = path.relative_to(base).with_suffix("").parts
            if "__pycache__" in parts:
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join((package, *parts))] = path
    return modules


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(body: list[ast.stmt], lazy: bool) -> Iterator[ast.Import | ast.ImportFrom]:
    """The import statements of ``body``: those that run when the module is imported
    (not under ``if TYPE_CHECKING``), and with ``lazy`` those inside functions too."""
    for stmt in body:
        if isinstance(stmt, ast.Import | ast.ImportFrom):
            yield stmt
        elif isinstance(stmt, ast.If) and _is_type_checking(stmt.test):
            yield from _imports(stmt.orelse, lazy)
        elif isinstance(stmt, ast.FunctionDef | ast.AsyncFunctionDef):
            if lazy:
                yield from _imports(stmt.body, lazy)
        else:
            for field in ("body", "orelse", "finalbody", "handlers", "cases"):
                for child in getattr(stmt, field, ()):
                    inner = (
                        child.body
                        if isinstance(child, ast.ExceptHandler | ast.match_case)
                        else [child]
                    )
                    yield from _imports(inner, lazy)


def _targets(module: str, stmt: ast.Import | ast.ImportFrom) -> Iterator[str]:
    """The dotted names an import statement of ``module`` names (modules or packages)."""
    if isinstance(stmt, ast.Import):
        yield from (alias.name for alias in stmt.names)
        return
    if stmt.level:
        package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
        parts = package.split(".")[: len(package.split(".")) - stmt.level + 1]
        base = ".".join([*parts, stmt.module] if stmt.module else parts)
    else:
        base = stmt.module or ""
    for alias in stmt.names:
        sub = f"{base}.{alias.name}"
        yield sub if sub in MODULES else base


def _graph(lazy: bool) -> dict[str, set[str]]:
    """Module -> the package modules it imports."""
    graph: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        graph[module] = {
            t
            for stmt in _imports(tree.body, lazy)
            for t in _targets(module, stmt)
            if t in MODULES and t != module
        }
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _is_cli(module: str) -> bool:
    """The command line: the ``archipel.cli`` package."""
    return module == "archipel.cli" or module.startswith("archipel.cli.")


def test_the_layout_reads_the_whole_package() -> None:
    assert {"archipel", "archipel.shared.moea.base", "archipel.island.evolve"} <= set(MODULES)
    graph = _graph(lazy=False)
    assert "archipel.shared.moea.base" in graph["archipel.shared.moea.nsga3"]


def test_no_import_circle_between_modules() -> None:
    """Neither the imports that run at import time nor those inside functions close a circle."""
    assert _circles(_graph(lazy=False)) == []
    assert _circles(_graph(lazy=True)) == []


def test_no_algorithm_imports_another() -> None:
    """Each algorithm builds on the base module; only the registry knows them all."""
    algorithms = {f"archipel.shared.moea.{n}" for n in ("nsga3", "dsnsga3", "rvea", "grea")}
    graph = _graph(lazy=True)
    for name in algorithms:
        assert graph[name] & algorithms == set(), name
    assert algorithms <= graph["archipel.shared.moea.registry"]


def test_only_the_command_line_imports_click() -> None:
    """Library code raises the project's exceptions; only the command line knows click."""
    offenders = sorted(
        {
            module
            for module, path in MODULES.items()
            if not _is_cli(module)
            for stmt in _imports(ast.parse(path.read_text(encoding="utf-8")).body, lazy=True)
            if any(t == "click" or t.startswith("click.") for t in _targets(module, stmt))
        }
    )
    assert offenders == []
