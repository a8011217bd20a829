"""pixelpath's modules import each other without a circle.

The graph is built from the source (ast): an edge ``a -> b`` for every ``import`` or ``from ... import``
of a pixelpath module ``b`` in module ``a``, at module level or inside a function; imports under
``if TYPE_CHECKING:`` are left out (they never run). ``from p import name`` is an edge to the module
``p.name`` when there is one, else to ``p``. The implicit import of a parent package's
``__init__`` is not an edge.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator, Mapping
from pathlib import Path

import pixelpath

ROOT = Path(pixelpath.__file__).parent


def _module_name(path: Path) -> str:
    parts = ["pixelpath", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import node, at any depth, except the bodies of ``if TYPE_CHECKING:``."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                yield from _imports(ast.Module(body=[child], type_ignores=[]))
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        yield from _imports(node)


def _known(name: str, modules: set[str]) -> str | None:
    """The longest prefix of the dotted ``name`` that is a pixelpath module."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        candidate = ".".join(parts[:k])
        if candidate in modules:
            return candidate
    return None


def import_graph(sources: Mapping[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """``{module: (source, is_package)}`` -> ``{module: modules it imports}`` (pixelpath only)."""
    modules = set(sources)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, (source, is_package) in sources.items():
        package = module if is_package else module.rpartition(".")[0]
        for node in _imports(ast.parse(source)):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join([*anchor, base] if base else anchor)
                targets = [f"{base}.{a.name}" if base else a.name for a in node.names]
            for target in targets:
                hit = _known(target, modules)
                if hit is not None and hit != module:
                    graph[module].add(hit)
    return graph


def find_cycle(graph: Mapping[str, set[str]]) -> list[str] | None:
    """One cycle ``[a, b, ..., a]`` of the directed graph, or None if it has none."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (found := visit(nxt)) is not None:
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)) is not None:
            return found
    return None


def _pixelpath_sources() -> dict[str, tuple[str, bool]]:
    return {
        _module_name(p): (p.read_text(encoding="utf-8"), p.name == "__init__.py")
        for p in sorted(ROOT.rglob("*.py"))
    }


def test_cycle_finder_on_toy_graphs() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"b", "c"}, "b": {"d"}, "c": {"d"}, "d": set()}) is None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"x": {"y"}, "y": {"z"}, "z": {"y"}}) == ["y", "z", "y"]


def test_graph_builder_on_toy_sources() -> None:
    sources = {
        "pixelpath.a": ("from pixelpath.b import thing\n", False),
        "pixelpath.b": ("def f():\n    from pixelpath import c\n", False),
        "pixelpath.c": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pixelpath.a\n"
            "from . import d\n",
            False,
        ),
        "pixelpath.d": ("import pixelpath.a as a\n", False),
        "pixelpath": ("", True),
    }
    graph = import_graph(sources)
    assert graph == {
        "pixelpath.a": {"pixelpath.b"},
        "pixelpath.b": {"pixelpath.c"},
        "pixelpath.c": {"pixelpath.d"},
        "pixelpath.d": {"pixelpath.a"},
        "pixelpath": set(),
    }
    assert find_cycle(graph) == [
        "pixelpath.a",
        "pixelpath.b",
        "pixelpath.c",
        "pixelpath.d",
        "pixelpath.a",
    ]


def test_the_graph_sees_real_imports() -> None:
    graph = import_graph(_pixelpath_sources())
    assert "pixelpath.errors" in graph["pixelpath.scenario.resolve"]
    assert "pixelpath.sim.world" in graph["pixelpath.cli.sim"]  # imported inside a function


def test_no_import_cycle() -> None:
    cycle = find_cycle(import_graph(_pixelpath_sources()))
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])
