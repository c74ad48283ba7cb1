"""`premover-data`: one command per stage, each made from the stage's registry entry (pipeline.py, cli/commands.py):
it parses options, calls one `api` function, prints the result; defaults and choices are the stages' config
dataclasses' own. The tools (backbone, setup-arena, verify, inspect, show) are written here."""

from __future__ import annotations

import sys

if __name__ == "__main__":  # python -m premover_data.cli.app: as run() does, before the imports below
    from premover_data.cli.signals import exit_at_once_on_signal

    exit_at_once_on_signal()
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional

import typer

from premover_data import __version__
from premover_data.backbones.options import Backbone
from premover_data.cli.commands import Force, Out, stage_command
from premover_data.cli.derive import derive
from premover_data.errors import EXIT_REJECTED, EXIT_USAGE, PremoverError
from premover_data.manifest import GOOD
from premover_data.parameters import SEED_HELP
from premover_data.pipeline import FOLDERS, STAGE_COMMANDS

app = typer.Typer(
    name="premover-data",
    help="Build Premover's training data (replayed frames with target masks, streaming prefixes, frozen pi0.5 "
         "hidden states) and train its heads. Every stage reads the previous stage's files and writes under --out; "
         "with no arguments a stage runs on the embedded default (synthesized demos in real LIBERO scenes).",
    epilog=f"Exit codes: 0 every input good; {EXIT_REJECTED} some inputs (files, demos) rejected, the others "
           f"processed (each one line on stderr, all in meta/report.json); {EXIT_USAGE} a usage, configuration or "
           f"input-folder error, nothing run; 1 a bug (a traceback; --debug shows one for any error).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
show_app = typer.Typer(help="Pictures of stage outputs.", no_args_is_help=True)
app.add_typer(show_app, name="show")


@dataclass
class Settings:
    debug: bool = False


def _version(value: bool) -> None:
    if value:
        typer.echo(f"premover-data {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    ctx: typer.Context,
    version: Annotated[Optional[bool], typer.Option("--version", callback=_version, is_eager=True,
                                                    help="Print the version and exit.")] = None,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks instead of one-line errors.")] = False,
) -> None:
    if isinstance(ctx.obj, Settings):
        ctx.obj.debug = ctx.obj.debug or debug


for _entry in STAGE_COMMANDS:  # demos, replay, prefixes, cache-hidden, train-heads, evaluate, rollout, speech
    app.command(_entry.name)(stage_command(_entry))


@app.command()
@derive()
def backbone(
    out: Out = FOLDERS["backbone"],
    force: Force = False,
    seed: Annotated[int, typer.Option(help=SEED_HELP)] = 0,
    demos: Annotated[Optional[Path], typer.Option(
        help="A folder of LIBERO-layout demo files: the action and state statistics are computed from them and "
             "written beside the weights (pi05: openpi's norm_stats.json; groot: statistics.json), so the rollout "
             "un-normalises the tiny policy's actions as a real checkpoint's.")] = None,
    kind: Annotated[Backbone, typer.Option("--backbone", help=(
        "pi05: LeRobot's pi05. groot: LeRobot's GR00T-N1.7 (the groot extra), in NVIDIA's raw checkpoint layout "
        "with its Qwen3-VL processor files made offline."))] = Backbone.pi05,
) -> None:
    """Write the embedded default backbone: a tiny random-init pi05 of LeRobot's exact architecture (small widths,
    the same 18 layers), as a checkpoint directory that loads like a real one; or a tiny GR00T-N1.7."""
    from premover_data import api

    typer.echo(str(api.make_backbone(out, seed=seed, demos=demos, force=force, backbone=kind)))


@app.command("setup-arena")
def setup_arena(
    target: Annotated[Optional[Path], typer.Argument(help="Where to make it (default: inside this package's own "
                                                         "virtual environment, PREFIX/vla-arena).")] = None,
    assets: Annotated[Optional[Path], typer.Option(help="VLA-Arena's asset tree (its hub download); LIBERO's "
                                                        "assets fill in the rest. Without it only LIBERO's "
                                                        "objects exist.")] = None,
    python: Annotated[Optional[str], typer.Option(help="The Python to make it with (default: this one's base "
                                                       "interpreter).")] = None,
) -> None:
    """Make VLA-Arena's simulator environment (robosuite 1.5.1, mujoco 3.3.7, numpy 1.26.4, vla-arena 1.0.0, its
    openpi evaluator's client) in its own virtual environment, link its assets and task files, and record where it
    is: `rollout --simulator vla_arena` and VLA-Arena's suites find it there ($PREMOVER_VLA_ARENA_PYTHON
    overrides). Idempotent."""
    from premover_data.sim.arena_setup import default_dir
    from premover_data.sim.arena_setup import setup_arena as make

    make(target or default_dir(), assets=assets, python=python, say=lambda line: typer.echo(line, err=True))


@app.command()
def verify(
    manifest: Annotated[Path, typer.Argument(help="Manifest YAML to check (never rewritten).")],
    out: Annotated[Optional[Path], typer.Option(
        help="Write here the manifest of the files present and good, each pinned (size, sha256, suite, task), "
             "with MANIFEST's name and split rule: replay --manifest reads it. Files absent are then no error.")] = (
        None),
    root: Annotated[Optional[Path], typer.Option(help="The folder the files are under (default: the manifest's "
                                                      "`root`, relative to the manifest).")] = None,
) -> None:
    """Check a manifest's demo files by byte size and sha256 (a truncated download fails here) and that each is a
    demo file the readers accept. Exit 3 when a file is damaged, or (without --out) missing."""
    from premover_data import api

    checks = api.verify(manifest, out=out, root=root)
    absent = [c for c in checks if c.status == "missing"]
    for check in checks:
        if out is None or check.status != "missing":
            typer.echo(f"{check.status:18} {check.path}" + (f"  ({check.detail})" if check.detail else ""))
    bad = [c for c in checks if c.status not in GOOD and (out is None or c.status != "missing")]
    good = len(checks) - len(bad) - (len(absent) if out is not None else 0)
    typer.echo(f"{good} of {len(checks)} files good" + (f", {len(absent)} absent; manifest of the {good} present: "
                                                       f"{out}" if out is not None else ""))
    if bad:
        raise typer.Exit(EXIT_REJECTED)


@app.command()
def inspect(
    files: Annotated[list[Path], typer.Argument(help="Demo HDF5 files (LIBERO or VLA-Arena).")],
) -> None:
    """Read demo files with the project's readers; print one line per file and one per bad demo."""
    from premover_data import api

    bad = 0
    for path, demos_read, problems in api.inspect_demos(files):
        if demos_read:
            d = demos_read[0]
            typer.echo(f"{path}: {len(demos_read)} demos, {d.layout.value}, {d.benchmark}/{d.suite}, "
                       f"'{d.instruction}'")
        for problem in problems:
            bad += 1
            typer.echo(str(problem), err=True)
    if bad:
        raise typer.Exit(EXIT_REJECTED)


@show_app.command("frames")
def show_frames(
    frames: Annotated[Path, typer.Argument(help="A replay output folder.")] = FOLDERS["frames"],
    out: Annotated[Optional[Path], typer.Option("--out", help="PNG to write (default: FRAMES/meta/frames.png).")] = (
        None),
    count: Annotated[int, typer.Option(min=1, help="Frames to show, spread over the dataset.")] = 4,
) -> None:
    """PNG grid of a few frames: per view the RGB, the target coverage per patch, the patch mask over the RGB."""
    from premover_data import api

    typer.echo(str(api.show_frames(frames, out or frames / "meta" / "frames.png", count)))


@show_app.command("rates")
def show_rates(
    sweep: Annotated[Path, typer.Argument(help="A folder of rollouts, one a word rate (--delivery typing:WPM).")],
    out: Annotated[Optional[Path], typer.Option("--out", help="Where rates.json and rates.png go (default: SWEEP).")
                   ] = None,
) -> None:
    """The rate sweep (the revision's Figure 6): success and wall-clock against words a minute, a line per
    protocol, from rollouts at several rates: rates.json (a DVC plot) and rates.png."""
    from premover_data import api

    for path in api.show_rates(sweep, out or sweep):
        typer.echo(str(path))


@show_app.command("tables")
def show_tables(
    folders: Annotated[list[Path], typer.Argument(help="Rollout folders, one a suite and a delivery each, or "
                                                       "folders holding them (a pipeline's data/table2).")],
    out: Annotated[Path, typer.Option("--out", help="Where tables.json, tables.md and tables.png go.")] = Path("."),
    title: Annotated[str, typer.Option("--title", help="The main table's name, e.g. Table 5.")] = "Table 2",
    condition: Annotated[list[str] | None, typer.Option("--condition", help="Only the folders of this condition "
                                                        "(typing, speaking, hypotheses, tokens); repeatable.")]
    = None,
) -> None:
    """The revision's tables from its rollouts: Table 2's layout (per condition, each method's success and Wall
    with the seeds' spread and its Relative Wall; LIBERO the mean over its suites, VLA-Arena's row beside), Wall per
    suite and Figure 1's waiting share, each beside the paper's pi0.5 numbers, with how the spread is computed and
    how many episodes errored. The ablations' and the fixed fractions' rollouts give Tables 3 and 5 the same way: a
    method's row is over the folders that ran it, so the ablations' folders join Table 1's."""
    from premover_data import api

    for path in api.show_tables(folders, out, title, tuple(condition or ())):
        typer.echo(str(path))


# Notices from the dependencies about the dependencies, not about the run: PEFT (which LeRobot imports once the groot
# extra installs it) warns at import that transformers 5.5 (LeRobot's pin) will not be supported by its next release
DEPENDENCY_NOTICES = ("ignore:Support for Transformers < 5.6 is deprecated in PEFT:FutureWarning",)


def quiet_dependency_notices() -> None:
    """DEPENDENCY_NOTICES ignored here and in the processes this one starts (workers, simulators, Ray actors read
    PYTHONWARNINGS at start)."""
    import builtins
    import os
    import warnings

    given = [w for w in os.environ.get("PYTHONWARNINGS", "").split(",") if w]
    for notice in DEPENDENCY_NOTICES:
        action, message, category = notice.split(":")
        warnings.filterwarnings(action, message=message, category=getattr(builtins, category))
    os.environ["PYTHONWARNINGS"] = ",".join([*given, *(n for n in DEPENDENCY_NOTICES if n not in given)])


def main(argv: list[str] | None = None) -> None:
    """The entry point: `--debug` anywhere on the line (before or after the command) shows the traceback of an error
    the user would see as one line; either way such an error exits 2. Ctrl-C (or SIGTERM) stops any command in one
    line, exit 130 (143), executors/stopping.py."""
    import traceback

    from premover_data.cli.signals import stopped_line
    from premover_data.executors.stopping import Stopped, stoppable

    args = list(sys.argv[1:] if argv is None else argv)
    settings = Settings(debug="--debug" in args)
    quiet_dependency_notices()
    try:
        with stoppable():
            app(args=[a for a in args if a != "--debug"], obj=settings)
    except PremoverError as exc:
        if settings.debug:
            traceback.print_exc()
        typer.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_USAGE)
    except Stopped as exc:
        if settings.debug:
            traceback.print_exc()
        else:  # an object the stop left half-built (a GL renderer) fails in its __del__ as the process ends: noise
            sys.unraisablehook = lambda unraisable: None
        typer.echo(stopped_line(exc.signum), err=True)
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()  # run()'s rule was set as this module began
