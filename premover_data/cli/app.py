"""`premover-data`: one command per stage; each parses options, calls one `api` function, prints the result.
Defaults and choices are the stages' config dataclasses' own."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional

import typer

from premover_data import __version__
from premover_data.cli.derive import derive
from premover_data.errors import EXIT_REJECTED, EXIT_USAGE, PremoverError
from premover_data.executors import Jobs
from premover_data.manifest import GOOD
from premover_data.parameters import SEED_HELP
from premover_data.pipeline import FOLDERS
from premover_data.stages.cache_hidden import CacheConfig
from premover_data.stages.demos import DemosConfig
from premover_data.stages.evaluate import EvaluateConfig
from premover_data.stages.prefixes import PrefixesConfig
from premover_data.stages.replay import ReplayConfig
from premover_data.stages.rollout import RolloutConfig
from premover_data.stages.speech import SpeechConfig
from premover_data.stages.train_heads import TrainConfig

Out = Annotated[Path, typer.Option("--out", help="Folder the stage writes its outputs under: a new or empty one, "
                                                  "or one this stage made (it resumes there).")]
Force = Annotated[bool, typer.Option("--force", help="Also write into a folder holding files no premover-data stage "
                                                     "made; only files of this stage's own names are replaced. "
                                                     "Never another stage's output.")]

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


def _print(report) -> None:
    """The report's problems and warnings on stderr, its headline on stdout; exit 3 when inputs were rejected."""
    for problem in report.problems:
        typer.echo(str(problem), err=True)
    for note in report.warnings:
        typer.echo(f"warning: {note}", err=True)
    typer.echo(report.headline)
    if report.problems:
        raise typer.Exit(EXIT_REJECTED)


@app.callback()
def main_options(
    ctx: typer.Context,
    version: Annotated[Optional[bool], typer.Option("--version", callback=_version, is_eager=True,
                                                    help="Print the version and exit.")] = None,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks instead of one-line errors.")] = False,
) -> None:
    if isinstance(ctx.obj, Settings):
        ctx.obj.debug = ctx.obj.debug or debug


@app.command()
@derive(config=DemosConfig, jobs=Jobs)
def demos(out: Out = FOLDERS["demos"], force: Force = False, *, config: DemosConfig, jobs: Jobs) -> None:
    """Synthesize demos in real LIBERO scenes with a scripted grasp-and-lift policy.

    Writes OUT/<suite>/<task>_demo.hdf5 in the released LIBERO layout, OUT/manifest.yaml (sizes, sha256, split)
    and OUT/meta/info.json. Re-running skips tasks already made with the same parameters.
    """
    from premover_data import api

    _print(api.make_demos(config, out, force=force, **jobs.kwargs()))


@app.command()
@derive(config=ReplayConfig, jobs=Jobs)
def replay(
    files: Annotated[Optional[list[Path]], typer.Argument(help="Demo HDF5 files; default: the manifest's.")] = None,
    manifest: Annotated[Optional[Path], typer.Option(help="Manifest of inputs and split rule (used when no FILES "
                                                         "are given).")] = FOLDERS["demos"] / "manifest.yaml",
    out: Out = FOLDERS["frames"],
    force: Force = False,
    *, config: ReplayConfig, jobs: Jobs,
) -> None:
    """Replay demo states in segmentation-enabled MuJoCo: both cameras as the policy sees them, target masks on
    the 16x16 patch grid, into OUT/data/shard-NNNNN.parquet, OUT/meta/info.json and OUT/meta/report.json.

    Prints the demos, frames and (frame, prefix) pairs it will make before starting. Resumable: a re-run skips
    shards already written with the same inputs and parameters. A bad demo is reported in one line and skipped; the
    others are replayed.
    """
    from premover_data import api

    _print(api.replay(out, config, manifest=None if files else manifest, files=files or [], force=force,
                      **jobs.kwargs()))


@app.command()
@derive(config=PrefixesConfig, jobs=Jobs)
def prefixes(
    frames: Annotated[Path, typer.Argument(help="A replay output folder.")] = FOLDERS["frames"],
    out: Out = FOLDERS["prefixes"],
    force: Force = False,
    *, config: PrefixesConfig, jobs: Jobs,
) -> None:
    """Four word-level prefixes per frame with readiness labels, into OUT/data/shard-NNNNN.parquet.

    A prefix is labelled ready (y = 1, focus loss applies) iff it has reached the word where the --readiness rule
    turns: where the task's primary target (the manipulated object) is identified among its look-alikes, or where
    it is named. OUT/meta/report.json has the label balance per suite and, per task, the referent, its look-alikes
    and both words; OUT/meta/emergence.png shows both words per task.
    """
    from premover_data import api

    _print(api.prefixes(frames, out, config, force=force, **jobs.kwargs()))


@app.command("cache-hidden")
@derive(config=CacheConfig, jobs=Jobs)
def cache_hidden(
    frames: Annotated[Path, typer.Argument(help="A replay output folder.")] = FOLDERS["frames"],
    prefixes: Annotated[Path, typer.Argument(help="A prefixes output folder.")] = FOLDERS["prefixes"],
    out: Out = FOLDERS["hidden"],
    force: Force = False,
    *, config: CacheConfig, jobs: Jobs,
) -> None:
    """Run the frozen pi0.5 backbone over every (frame, prefix) pair and cache layer-k hidden states: image patches
    and the prefix's own tokens, into OUT/data/shard-NNNNN.safetensors with OUT/index/shard-NNNNN.parquet.

    Prints the projected size first and refuses to start when the disk cannot hold it. Refuses, in one line, a
    checkpoint whose weights do not cover every parameter of LeRobot's pi05 (LeRobot itself would go on with random
    weights). The backbone identity recorded is the sha256 of the weight file loaded. Resumable like replay.
    """
    from premover_data import api

    _print(api.cache_hidden(frames, prefixes, out, config, force=force, **jobs.kwargs()))


@app.command("train-heads")
@derive(config=TrainConfig)
def train_heads(
    hidden: Annotated[Path, typer.Argument(help="A cache-hidden output folder.")] = FOLDERS["hidden"],
    frames: Annotated[Path, typer.Argument(help="The replay output the cache was built from (target masks).")] = Path(
        "data/frames"),
    out: Out = FOLDERS["heads"],
    prefixes: Annotated[Path | None, typer.Option(
        help="Recipe v2: the prefixes folder the cache was built from (what each prefix identifies).")] = None,
    force: Force = False,
    *, config: TrainConfig,
) -> None:
    """Train f_img, f_lang and tau on the cache (read through memory maps, a batch ahead of the compute; a bfloat16
    cache feeds float32 heads): OUT/heads.safetensors,
    OUT/config.json (every hyperparameter, the cache's identity, the package source's sha256), OUT/metrics.json
    (dvc metrics)
    and OUT/plots/curves.json (dvc plots). A recipe v2 cache trains the revision's heads (a learned layer mix, a
    readiness MLP, focus, region-contrastive and readiness losses) on the regions of --prefixes; the paper makes
    one pass (--epochs 1)."""
    from premover_data import api

    typer.echo(api.train_heads(hidden, frames, out, config, prefixes, force=force).headline)


@app.command()
@derive(config=EvaluateConfig)
def evaluate(
    heads: Annotated[Path, typer.Argument(help="heads.safetensors from train-heads.")] = Path(
        "data/heads/heads.safetensors"),
    hidden: Annotated[Path, typer.Argument(help="The cache-hidden folder.")] = FOLDERS["hidden"],
    frames: Annotated[Path, typer.Argument(help="The replay folder (masks, images).")] = FOLDERS["frames"],
    prefixes: Annotated[Path, typer.Argument(help="The prefixes folder (word counts, emergence).")] = Path(
        "data/prefixes"),
    out: Out = FOLDERS["eval"],
    force: Force = False,
    *, config: EvaluateConfig,
) -> None:
    """Measure trained heads on held-out episodes: focus IoU, AUROC and precision at K against the target masks,
    readiness accuracy and F1, the commit point against the referent's emergence, and the seconds the gate saves
    on the streaming timeline (one token every 12 simulator steps at ~13 Hz), over all frames and over each
    episode's first frame (the idle initial scene the gate sees at deployment). OUT/metrics.json, OUT/focus.png."""
    from premover_data import api

    metrics = api.evaluate(heads, hidden, frames, prefixes, out, config, force=force)
    typer.echo(f"{metrics.headline}; {out / 'metrics.json'}")


@app.command()
@derive(config=RolloutConfig, jobs=Jobs)
def rollout(
    heads: Annotated[Path, typer.Argument(help="heads.safetensors from train-heads (its config.json beside it).")] = (
        FOLDERS["heads"] / "heads.safetensors"),
    out: Out = FOLDERS["rollout"],
    force: Force = False,
    *, config: RolloutConfig, jobs: Jobs,
) -> None:
    """Streaming rollouts: pi05 acts in LIBERO or VLA-Arena (VLA-Arena's simulator in its own venv and process)
    while the instruction arrives one token every STEPS_PER_TOKEN steps, under each protocol from the same initial
    states and noise. OUT/data/shard-NNNNN.parquet (one episode
    each: success, steps, held steps, commit step and tokens, wall-clock, the r_t trace), OUT/metrics.json,
    OUT/table.md and OUT/table.png (the paper's Table 1 layout), OUT/videos/ (--videos). Several --alpha or --top-k
    values calibrate (the paper: --episodes 10-14 --alpha 0,0.1,...,1): OUT/calibration.json and .png; pass that
    file to the evaluation run as --calibration. Resumable per episode; refuses, before any episode, heads trained
    on another backbone, precision or prompt format, a checkpoint without what un-normalises its actions, an unknown
    suite or task, or an episode beyond the task's initial states."""
    from premover_data import api

    _print(api.rollout(heads, out, config, force=force, **jobs.kwargs()))


@app.command()
@derive(config=SpeechConfig, jobs=Jobs)
def speech(out: Out = FOLDERS["speech"], force: Force = False, *, config: SpeechConfig, jobs: Jobs) -> None:
    """Speak every instruction of the chosen suites at --wpm (flite or espeak-ng) and recognise it as a stream
    (pocketsphinx, in --chunk-s chunks): OUT/data/shard-NNNNN.parquet (per instruction: the audio's checksum and
    measured rate, every partial hypothesis with its time, the final words' times, the transcript and its word error
    rate, each instruction word's arrival) and OUT/schedule.json, those arrivals as a rollout delivery schedule
    (`rollout --delivery schedule:OUT/schedule.json`). One shard per suite, resumable."""
    from premover_data import api

    _print(api.speech(out, config, force=force, **jobs.kwargs()))


@app.command()
@derive()
def backbone(
    out: Out = FOLDERS["backbone"],
    force: Force = False,
    seed: Annotated[int, typer.Option(help=SEED_HELP)] = 0,
    demos: Annotated[Optional[Path], typer.Option(
        help="A folder of LIBERO-layout demo files: openpi's action and state statistics (norm_stats.json) are "
             "computed from them and written beside the weights, so the rollout un-normalises the tiny policy's "
             "actions as an openpi checkpoint's.")] = None,
) -> None:
    """Write the embedded default backbone: a tiny random-init pi05 of LeRobot's exact architecture (small widths,
    the same 18 layers), as a checkpoint directory that loads like a real one."""
    from premover_data import api

    typer.echo(str(api.make_backbone(out, seed=seed, demos=demos, force=force)))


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


def main(argv: list[str] | None = None) -> None:
    """The entry point: `--debug` anywhere on the line (before or after the command) shows the traceback of an error
    the user would see as one line; either way such an error exits 2. Ctrl-C (or SIGTERM) stops any command in one
    line, exit 130 (143), executors/stopping.py."""
    import traceback

    from premover_data.executors.stopping import Stopped, stoppable

    args = list(sys.argv[1:] if argv is None else argv)
    settings = Settings(debug="--debug" in args)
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
        typer.echo(f"stopped ({exc}): no partial file is left under a final name; the same command resumes where "
                   f"this run stopped", err=True)
        sys.exit(exc.exit_code)


if __name__ == "__main__":
    main()
