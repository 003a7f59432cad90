"""The package structure: no import cycles, and each outside library behind its one package.

The import graph is read from the source with `ast` (every `import` and `from … import`, also
those inside functions), so a cycle that only a lazy import closes is found too.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("taskctl", "urdf_gen")


def _modules() -> dict[str, Path]:
    """Module name → source file, for every module of taskctl and urdf_gen."""
    out: dict[str, Path] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(path: Path) -> Iterator[str]:
    """Every absolute module name that `path` imports (`from a.b import c` gives a.b.c or a.b)."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for alias in node.names:
                full = f"{node.module}.{alias.name}"
                yield full if full in MODULES else node.module


def _graph(group: int | None) -> dict[str, set[str]]:
    """Import graph between our modules; with `group`, between packages `taskctl.<group>`."""

    def node(name: str) -> str:
        parts = name.split(".")
        return ".".join(parts[: group + 1]) if group is not None else name

    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        edges = graph.setdefault(node(name), set())
        for target in _imports(path):
            if target in MODULES and node(target) != node(name):
                edges.add(node(target))
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _importers(library: str) -> list[str]:
    return sorted(
        name
        for name, path in MODULES.items()
        if any(t == library or t.startswith(library + ".") for t in _imports(path))
    )


def test_cycle_finder_finds_a_cycle() -> None:
    """The cycle check itself: a two-module loop and a three-module loop are both reported."""
    graph = {"a": {"b"}, "b": {"a"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": {"a"}}
    assert _cycles(graph) == [["a", "b"], ["c", "d", "e"]]


@pytest.mark.parametrize("group", [None, 1], ids=["modules", "packages"])
def test_no_import_cycles(group: int | None) -> None:
    """No module, and no package of taskctl (taskctl.model, taskctl.control, …), imports itself."""
    assert _cycles(_graph(group)) == []


def test_only_the_link_package_imports_zenoh() -> None:
    """Zenoh is imported in taskctl/link and nowhere else in taskctl or urdf_gen."""
    assert all(name.startswith("taskctl.link.") for name in _importers("zenoh"))
    assert _importers("zenoh")


def test_only_the_record_package_imports_rerun() -> None:
    """Rerun is imported in taskctl/record and nowhere else (view runs the viewer executable)."""
    assert all(name.startswith("taskctl.record.") for name in _importers("rerun"))
    assert _importers("rerun")


@pytest.mark.parametrize("core", ["taskctl.control", "taskctl.model"])
def test_core_imports_neither_wire_nor_edges(core: str) -> None:
    """The control core and the model import no wire, CLI, daemon, robot or recording module."""
    edges = {
        target
        for name, path in MODULES.items()
        if name == core or name.startswith(core + ".")
        for target in _imports(path)
    }
    forbidden = ("taskctl.link", "taskctl.cli", "taskctl.serve", "taskctl.robot", "taskctl.record")
    assert sorted(t for t in edges if t.startswith(forbidden)) == []
    assert not any(t.split(".")[0] in {"zenoh", "rerun"} for t in edges)


def test_urdf_gen_never_imports_taskctl() -> None:
    """urdf_gen stands alone: DH/TOML → URDF without the controller."""
    for name, path in MODULES.items():
        if name.startswith("urdf_gen"):
            assert not any(t.startswith("taskctl") for t in _imports(path)), name


MAX_LINES = 500
"""No source file of taskctl, urdf_gen or benchmarks is longer (issue 12: one concept a file)."""

TOO_LONG_FOR_NOW: set[str] = set()
"""Files excused while other work rewrites them (none left)."""


def _source_lengths() -> dict[str, int]:
    """Lines per .py file of taskctl, urdf_gen and benchmarks, by path from the repository."""
    return {
        path.relative_to(ROOT).as_posix(): len(path.read_text(encoding="utf-8").splitlines())
        for package in (*PACKAGES, "benchmarks")
        for path in sorted((ROOT / package).rglob("*.py"))
    }


def test_no_source_file_is_over_500_lines() -> None:
    """Every source file has at most MAX_LINES lines, but the listed ones in flight."""
    lengths = _source_lengths()
    too_long = {p: n for p, n in lengths.items() if n > MAX_LINES and p not in TOO_LONG_FOR_NOW}
    assert not too_long, f"over {MAX_LINES} lines, split by concept: {too_long}"


def test_exclusions_from_the_size_rule_are_still_needed() -> None:
    """An excluded file that is gone or got short enough must leave TOO_LONG_FOR_NOW."""
    lengths = _source_lengths()
    shrunk = {p for p in TOO_LONG_FOR_NOW if lengths.get(p, 0) <= MAX_LINES}
    assert not shrunk, f"no longer over {MAX_LINES} lines, drop from TOO_LONG_FOR_NOW: {shrunk}"
