"""The pipeline declared once: every command a DVC stage runs, the package modules it runs (whose import closure,
code_deps.py, is that stage's code), what it reads and writes by default, its params.yaml section and the outputs
it writes; the folders the stages write by default.

The CLI takes its default folders from here; the three dvc.yaml files are generated from here (graphs.py declares
their stages, scripts/dvc_yaml.py writes them, tests/test_architecture.py fails on any other text). A DVC stage
never depends on cli/ or api.py: they only parse options and call a stage, so a new command re-runs nothing.

To add a stage: its module under stages/ (a config dataclass and a `Stage`), a `Command` here, a function in
api.py, a command in cli/app.py, a `Step` in graphs.py, then `scripts/dvc_yaml.py`."""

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
class Output:
    """A file or folder a command writes under its --out ("": --out itself), as a DVC stage declares it: among its
    `outs`, `metrics` or `plots`; `persist`: kept between runs (the stages resume from their markers); `cache`:
    kept in DVC's cache; `plot`: a plot's x and y; `note`: the comment the dvc.yaml gives it."""

    path: str = ""
    section: str = "outs"
    persist: bool = False
    cache: bool = True
    plot: tuple[str, str] | None = None
    note: str = ""


FOLDER = Output(persist=True)  # a stage's whole output folder, resumed between runs
ROLLOUT_OUTPUTS = (Output("data", persist=True), Output("meta", persist=True), Output("videos", persist=True),
                   Output("table.md"), Output("table.png"), Output("split.png"),
                   Output("metrics.json", "metrics", cache=False, note="Table 1: success and wall-clock per protocol"))


@dataclass(frozen=True)
class Command:
    """A command a DVC stage runs: `runs`, the package modules (under premover_data) whose import closure is the
    code it runs; `reads`, its arguments' default inputs (FOLDERS' names, or paths under them); `writes`, its
    default --out (a FOLDERS name); `section`, its params.yaml section; `outputs`, what it writes under --out."""

    name: str
    runs: tuple[str, ...]
    reads: tuple[str, ...] = ()
    writes: str = ""
    section: str = ""
    outputs: tuple[Output, ...] = (FOLDER,)

    def code(self) -> list[str]:
        return dependency_paths(self.runs)


COMMANDS = {c.name: c for c in (
    Command("demos", ("stages.demos",), writes="demos", section="demos"),
    Command("verify", ("stages.verify",), outputs=(Output(cache=False),)),
    Command("replay", ("stages.replay",), writes="frames", section="replay"),
    Command("prefixes", ("stages.prefixes",), reads=("frames",), writes="prefixes", section="prefixes"),
    Command("backbone", ("stages.backbone",), writes="backbone", section="backbone"),
    Command("cache-hidden", ("stages.cache_hidden",), reads=("frames", "prefixes"), writes="hidden",
            section="cache"),
    Command("train-heads", ("stages.train_heads",), reads=("hidden", "frames"), writes="heads", section="heads",
            outputs=(Output("heads.safetensors"), Output("config.json"),
                     Output("metrics.json", "metrics", cache=False),
                     Output("plots/curves.json", "plots", cache=False, plot=("epoch", "eval_loss")))),
    Command("evaluate", ("stages.evaluate",), reads=("heads/heads.safetensors", "hidden", "frames", "prefixes"),
            writes="eval", outputs=(Output("focus.png"), Output("metrics.json", "metrics", cache=False))),
    Command("rollout", ("stages.rollout",), reads=("heads/heads.safetensors",), writes="rollout", section="rollout",
            outputs=ROLLOUT_OUTPUTS),
    Command("speech", ("stages.speech",), writes="speech", section="speech",
            outputs=(Output("data"), Output("schedule.json", cache=False), Output("hypotheses.json", cache=False),
                     Output("meta/report.json", "metrics", cache=False))),
    Command("show", ("show",), outputs=()),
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
