"""The house's shape: imports run one way (no circle among the package's modules, counting the imports inside
functions, which hide a circle from Python but not from a reader), and no module grows past 400 lines."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).parent.parent / "premover_data"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports anywhere in its text (`from a import b` counts a.b when b is a
    module). The package root (premover_data/__init__.py: its version) is left out."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
        graph[name] = {m for m in found if m in modules and m not in (name, "premover_data")}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    seen, on_path, path, found = set(), set(), [], []

    def visit(node: str) -> None:
        seen.add(node)
        on_path.add(node)
        path.append(node)
        for nxt in sorted(graph[node]):
            if nxt in on_path:
                found.append(path[path.index(nxt):] + [nxt])
            elif nxt not in seen:
                visit(nxt)
        path.pop()
        on_path.discard(node)

    for node in sorted(graph):
        if node not in seen:
            visit(node)
    return found


def test_the_cycle_finder_finds_a_circle_and_passes_a_line():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []


def test_no_import_circle_among_the_package_modules():
    graph = import_graph()
    assert "premover_data.backbones.checkpoint" in graph["premover_data.backbones.pi05"]  # the graph sees imports
    assert cycles(graph) == []


def test_no_module_over_400_lines():
    long = {module_name(p): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > 400}
    assert long == {}
