"""The package code a command runs, read from the import statements (no module is imported): the modules its entry
modules import, anywhere in their text (an import inside a function runs as surely as one at the top), and so on.

One definition serves three readers: every DVC stage's code dependencies (graphs.py writes them into the dvc.yaml
files), the import-circle test, and the heads' `code_sha256` (`files_sha256` of train-heads' own code: the same
files DVC hashes for that stage, so a change elsewhere leaves the heads' bytes as they are)."""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path
from typing import Iterable

PACKAGE = Path(__file__).resolve().parent
ROOT = "premover_data"
# a subpackage is one dependency (its folder, data files included); `stages` is one module per stage, so a stage
# depends on its own module, never on the others'
PER_MODULE = {"stages"}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports anywhere in its text (`from a import b` counts a.b when b is a
    module). The package root (its version and the numeric floor's pin, run by every process) is not a node: every
    closure holds it. Read once per process (the code does not change under it); not to be modified."""
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
        graph[name] = {m for m in found if m in modules and m not in (name, ROOT)}
    return graph


def closure(entries: Iterable[str], graph: dict[str, set[str]] | None = None) -> set[str]:
    """The entry modules (names under the package: "stages.replay") and every package module they import,
    transitively, with the package root."""
    graph = import_graph() if graph is None else graph
    seen, todo = set(), [ROOT, *(f"{ROOT}.{m}" for m in entries)]
    while todo:
        module = todo.pop()
        if module not in seen:
            if module not in graph:
                raise KeyError(f"{module}: no such module in the package")
            seen.add(module)
            todo += graph[module]
    return seen


def dependency_paths(entries: Iterable[str]) -> list[str]:
    """The paths, relative to the repository, that the entry modules' code is in: a subpackage's folder, else the
    module's file; sorted."""
    graph = import_graph()
    paths = set()
    for module in closure(entries, graph):
        parts = module.split(".")[1:]
        if parts and parts[0] not in PER_MODULE and (PACKAGE / parts[0]).is_dir():
            paths.add(f"{ROOT}/{parts[0]}")
        elif not parts or (PACKAGE / "/".join(parts)).is_dir():
            paths.add("/".join([ROOT, *parts, "__init__.py"]))
        else:
            paths.add("/".join([ROOT, *parts]) + ".py")
    return sorted(paths)


def files_sha256(paths: Iterable[str]) -> str:
    """sha256 over every file under the paths (relative to the repository), each by its path and bytes, as DVC
    hashes them: compiled caches left out. The same in any clone of the same code (a commit id would make the same
    bytes differ by history)."""
    digest = hashlib.sha256()
    files = set()
    for rel in paths:
        path = PACKAGE.parent / rel
        files |= {p for p in path.rglob("*") if p.is_file()} if path.is_dir() else {path}
    for path in sorted(files, key=lambda p: p.relative_to(PACKAGE.parent).as_posix()):
        rel = path.relative_to(PACKAGE.parent).as_posix()
        if "__pycache__" not in rel.split("/") and path.suffix != ".pyc":
            digest.update(rel.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()
