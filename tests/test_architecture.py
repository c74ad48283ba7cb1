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


# the package modules each command runs (its closure is followed); api.py and cli/ are listed, not followed (they
# import every stage)
COMMAND_MODULES = {"demos": ["stages.demos"], "replay": ["stages.replay"], "prefixes": ["stages.prefixes"],
                   "backbone": ["backbones.tiny", "backbones.actions", "sources.libero", "stages.outputs"],
                   "cache-hidden": ["stages.cache_hidden"], "train-heads": ["stages.train_heads"], "evaluate": ["stages.evaluate"],
                   "rollout": ["stages.rollout"], "verify": ["manifest", "stages.outputs"],
                   "show": ["show", "stages.outputs"],
                   "speech": ["stages.speech"]}
PACKAGES = {"artifacts", "backbones", "cli", "executors", "heads", "language", "rollout", "sim", "sources", "speech",
            "stages", "transforms"}


def code_dependencies(commands: list[str]) -> list[str]:
    """The premover_data paths (a subpackage's folder, else the module's file) that the commands' code is in."""
    graph = import_graph()
    seen, todo = set(), [f"premover_data.{m}" for c in commands for m in COMMAND_MODULES[c]]
    while todo:
        module = todo.pop()
        if module not in seen:
            seen.add(module)
            todo += graph[module]
    paths = {"premover_data/api.py", "premover_data/cli"}
    for module in seen:
        parts = module.split(".")[1:]
        if parts[0] in PACKAGES and not (parts[0] == "stages" and len(parts) > 1):
            paths.add(f"premover_data/{parts[0]}")
        else:
            paths.add("premover_data/" + "/".join(parts) + ("/__init__.py" if module + ".__init__" in graph
                                                              else ".py"))
    return sorted(paths)


def dvc_stages():
    import yaml

    root = PACKAGE.parent
    for dvc_file in (root / "dvc.yaml", *sorted(root.glob("pipelines/*/dvc.yaml"))):
        for name, stage in yaml.safe_load(dvc_file.read_text())["stages"].items():
            stage = stage.get("do", stage)
            commands = [part.split()[1] for part in str(stage["cmd"]).split("&&")]
            prefix = "" if dvc_file.parent == root else "../../"
            code = [d[len(prefix):] for d in stage["deps"] if d.startswith(prefix + "premover_data")]
            yield dvc_file, name, commands, code


def test_every_dvc_stage_depends_on_all_the_code_its_commands_import():
    """A stage's code dependencies cover the import closure of what its commands run (the command line's cli/ and
    api.py included): a change anywhere in that code re-runs it."""
    for dvc_file, name, commands, deps in dvc_stages():
        missing = sorted(set(code_dependencies(commands)) - set(deps))
        assert missing == [], (dvc_file, name, "scripts/dvc_deps.py adds them")


def test_no_branch_on_a_benchmarks_name_outside_the_registry():
    """What differs between benchmarks is asked of their entry (premover_data/benchmarks.py); only the LIBERO-layout
    reader, which tells a file's benchmark from its path, names one."""
    import re

    branch = re.compile(r"(benchmark|simulator)\s*[!=]=|Simulator\.(libero|vla_arena)"
                        r"""|[!=]= ["'](libero|vla_arena)["']""")
    found = [f"{p.relative_to(PACKAGE)}:{n}" for p in PACKAGE.rglob("*.py")
             if p.relative_to(PACKAGE).as_posix() not in ("benchmarks.py", "sources/libero.py")
             for n, line in enumerate(p.read_text().splitlines(), 1) if branch.search(line.split("#")[0])]
    assert found == []
    assert branch.search('if demo.benchmark == "libero":') and branch.search("if simulator == Simulator.vla_arena:")


def test_every_benchmark_entry_answers_for_its_suites():
    from premover_data.benchmarks import BENCHMARKS, SIMULATORS, benchmark_of_suite

    assert benchmark_of_suite("libero_goal").name == "libero"
    assert benchmark_of_suite("safety_static_obstacles/level_1").name == "vla_arena"
    for entry in BENCHMARKS.values():
        assert entry.simulator in SIMULATORS and entry.name in SIMULATORS[entry.simulator].runs
        assert set(entry.split) == {"train", "calibration", "evaluation"}
