"""The house's shape: imports run one way (no circle among the package's modules, counting the imports inside
functions, which hide a circle from Python but not from a reader), and no module grows past 400 lines."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from premover_data.code_deps import import_graph, module_name
from premover_data.errors import ConfigError

PACKAGE = Path(__file__).parent.parent / "premover_data"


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


def test_every_dvc_yaml_is_what_its_declaration_writes():
    """The three dvc.yaml files are generated (graphs.py over the registry of pipeline.py): each stage's code
    dependencies are the import closure of the commands on its cmd line, no more and no less, so a change anywhere
    in that code re-runs it and a change elsewhere (cli/, api.py, another stage) does not."""
    import yaml

    from premover_data.graphs import GRAPHS

    for graph in GRAPHS:
        assert (PACKAGE.parent / graph.path).read_text() == graph.text(), f"{graph.path}: run scripts/dvc_yaml.py"
        for name, stage in yaml.safe_load(graph.text())["stages"].items():
            deps = stage.get("do", stage)["deps"]
            assert not {f"{graph.prefix}premover_data/cli", f"{graph.prefix}premover_data/api.py"} & set(deps), name
    assert [g.path for g in GRAPHS] == ["dvc.yaml", *sorted(p.relative_to(PACKAGE.parent).as_posix()
                                                            for p in PACKAGE.parent.glob("pipelines/*/dvc.yaml"))]


def test_code_dependencies_follow_imports_inside_functions_and_name_folders():
    from premover_data.pipeline import code_dependencies

    heads = code_dependencies(["train-heads"])
    assert "premover_data/heads" in heads and "premover_data/stages/train_heads.py" in heads
    assert "premover_data/__init__.py" in heads  # the version and the numeric floor, run by every process
    assert "premover_data/stages/replay.py" not in heads and "premover_data/rollout" not in heads
    assert "premover_data/sim" in code_dependencies(["replay"])  # imported inside functions only
    with pytest.raises(ConfigError, match=r"^'train-head' is not a pipeline command \(did you mean train-heads"):
        code_dependencies(["train-head"])


def test_the_heads_code_sha256_is_the_digest_of_the_code_dvc_hashes_for_train_heads(tmp_path):
    from premover_data.code_deps import files_sha256
    from premover_data.pipeline import code_dependencies
    from premover_data.stages.train_heads import code_sha256

    assert code_sha256() == files_sha256(code_dependencies(["train-heads"]))
    assert code_sha256() != files_sha256([*code_dependencies(["train-heads"]), "premover_data/cli"])


def test_every_registered_command_is_a_command_of_the_cli():
    from premover_data.cli.app import app, show_app
    from premover_data.pipeline import COMMANDS

    names = {c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands}
    assert set(COMMANDS) - {"show"} <= names and show_app.registered_commands


def test_api_only_builds_and_runs_a_stage():
    """api.py is in no stage's dependencies, so it holds no logic: no branch, loop, try or with in it."""
    tree = ast.parse((PACKAGE / "api.py").read_text())
    logic = [f"api.py:{node.lineno}" for node in ast.walk(tree)
             if isinstance(node, (ast.If, ast.For, ast.While, ast.Try, ast.With, ast.IfExp))]
    assert logic == []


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


def variant_tests() -> dict[str, tuple[str, str, str]]:
    """Per variant registry: (the module that holds its classes, a pattern of a test of one of its names, a line
    the pattern must find)."""
    from premover_data.rollout.clocks import CLOCKS
    from premover_data.rollout.delivery import DELIVERIES

    def named(names) -> str:
        names = "|".join(map(str, names))
        return rf"""(==|!=|\bin\b) *[(\[]?["']({names})["']|["']({names})["'] *(==|!=|\bin\b)"""

    return {
        "delivery": ("rollout/delivery.py", named(DELIVERIES), 'if kind == "hypotheses":'),
        "clock": ("rollout/clocks.py", named(CLOCKS) + r"|(\bis|is not|==|!=) *ClockKind\.\w+|ClockKind\.\w+ *(==|!=)",
                  "if config.clock == ClockKind.host else None"),
        "recipe": ("recipes.py", r"""(\bis|is not|==|!=) *Recipe\.v[12]\b|Recipe\.v[12] *(==|!=)|[!=]= *["']v[12]["']""",
                   "if config.recipe is Recipe.v2:"),
    }


@pytest.mark.parametrize("variant", ["delivery", "clock", "recipe"])
def test_no_test_of_a_variant_outside_its_class(variant):
    """What differs between a variant's kinds (deliveries, clocks, recipes) is asked of the kind (its registered
    class: rollout/delivery.py, rollout/clocks.py, recipes.py), never by comparing its name or identity."""
    import re

    home, pattern, example = variant_tests()[variant]
    test = re.compile(pattern)
    found = [f"{p.relative_to(PACKAGE)}:{n}" for p in PACKAGE.rglob("*.py") if p.relative_to(PACKAGE).as_posix() != home
             for n, line in enumerate(p.read_text().splitlines(), 1) if test.search(line.split("#")[0])]
    assert found == []
    assert test.search(example)


def test_the_variant_registries_hold_their_kinds():
    from premover_data.rollout.clocks import CLOCKS
    from premover_data.rollout.delivery import DELIVERIES

    assert set(DELIVERIES) == {"tokens", "typing", "speaking", "schedule", "hypotheses"}
    assert set(CLOCKS) == {"simulated", "host"}


def test_every_benchmark_entry_answers_for_its_suites():
    from premover_data.benchmarks import BENCHMARKS, SIMULATORS, benchmark_of_suite

    assert benchmark_of_suite("libero_goal").name == "libero"
    assert benchmark_of_suite("safety_static_obstacles/level_1").name == "vla_arena"
    for entry in BENCHMARKS.values():
        assert entry.simulator in SIMULATORS and entry.name in SIMULATORS[entry.simulator].runs
        assert set(entry.split) == {"train", "calibration", "evaluation"}
