"""The pipeline declared once: every command a DVC stage runs and the package modules it runs, whose import
closure (code_deps.py) is that stage's code; the folders the stages write by default.

The CLI takes its default folders from here. `scripts/dvc_deps.py` writes every dvc.yaml stage's code dependencies
from here (the closure of the commands on its `cmd` line), and tests/test_architecture.py fails when a committed
dvc.yaml's differ. A DVC stage never depends on cli/ or api.py: they only parse options and call a stage, so a new
command re-runs nothing.

To add a stage: its module under stages/ (a config dataclass and a `Stage`), a line here, a function in api.py, a
command in cli/app.py, then `scripts/dvc_deps.py` for its dvc.yaml entries."""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from premover_data.code_deps import dependency_paths
from premover_data.errors import ConfigError

# where each stage writes by default, relative to the folder it runs in (the repository root for the embedded default)
FOLDERS = {name: Path("data") / name
           for name in ("demos", "frames", "prefixes", "backbone", "hidden", "heads", "eval", "rollout", "speech")}


@dataclass(frozen=True)
class Command:
    """A command a DVC stage runs: `runs`, the package modules (under premover_data) whose import closure is the
    code it runs."""

    name: str
    runs: tuple[str, ...]

    def code(self) -> list[str]:
        return dependency_paths(self.runs)


COMMANDS = {c.name: c for c in (
    Command("demos", ("stages.demos",)),
    Command("verify", ("stages.verify",)),
    Command("replay", ("stages.replay",)),
    Command("prefixes", ("stages.prefixes",)),
    Command("backbone", ("stages.backbone",)),
    Command("cache-hidden", ("stages.cache_hidden",)),
    Command("train-heads", ("stages.train_heads",)),
    Command("evaluate", ("stages.evaluate",)),
    Command("rollout", ("stages.rollout",)),
    Command("speech", ("stages.speech",)),
    Command("show", ("show",)),
)}


def command(name: str) -> Command:
    """The registered command `name`; an unknown one is one line with the close names."""
    if name not in COMMANDS:
        close = difflib.get_close_matches(name, COMMANDS, n=3)
        raise ConfigError(f"{name!r} is not a pipeline command" + (f" (did you mean {', '.join(close)}?)" if close
                                                                    else f"; one of {', '.join(COMMANDS)}"))
    return COMMANDS[name]


def code_dependencies(commands: Iterable[str]) -> list[str]:
    """The package paths a DVC stage running these commands depends on: the union of their code, sorted."""
    return sorted({path for name in commands for path in command(name).code()})


def dvc_files(root: Path) -> list[Path]:
    """A checkout's DVC pipelines: the embedded default's dvc.yaml and each pipelines/*/dvc.yaml."""
    return [root / "dvc.yaml", *sorted(root.glob("pipelines/*/dvc.yaml"))]


def dvc_prefix(dvc_file: Path) -> str:
    """How a dvc.yaml names the repository's root: pipelines/*/ run two folders down."""
    return "../../" if dvc_file.parent.parent.name == "pipelines" else ""


def dvc_stages(dvc_file: Path):
    """(stage name, the premover-data commands its `cmd` runs, the package paths it lists among its deps) of each
    stage of a dvc.yaml; a `foreach` stage's `do` is its stage. Paths are relative to the repository."""
    import yaml

    prefix = dvc_prefix(dvc_file)
    for name, stage in yaml.safe_load(dvc_file.read_text())["stages"].items():
        stage = stage.get("do", stage)
        commands = [part.split()[1] for part in str(stage["cmd"]).split("&&")]
        code = [d[len(prefix):] for d in stage["deps"] if d.startswith(prefix + "premover_data")]
        yield name, commands, code
