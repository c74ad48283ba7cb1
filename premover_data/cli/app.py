"""`premover-data`: one command per stage; each parses options, calls one `api` function, prints the result.
Defaults and choices are the stages' config dataclasses' own."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional

import typer

from premover_data import __version__
from premover_data.backbones.options import Attention, PromptFormat
from premover_data.cli.options import (Device, ExecutorOption, Out, RayActors, RayAddress, RayCpus, RayGpus, Seed,
                                      Splits, Threads, Workers, float_list, int_list, str_list)
from premover_data.errors import EXIT_REJECTED, EXIT_USAGE, PremoverError
from premover_data.executors import Executor, RayOptions
from premover_data.language.prefixes import Readiness
from premover_data.manifest import GOOD
from premover_data.rollout.tasks import Simulator
from premover_data.sim.orientation import Orientation
from premover_data.sim.resize import Resize
from premover_data.stages.cache import CacheConfig
from premover_data.stages.demos import DemosConfig
from premover_data.stages.evaluate import EvaluateConfig
from premover_data.stages.heads import TrainConfig
from premover_data.stages.prefixes import InstructionSource, PrefixesConfig
from premover_data.stages.replay import ReplayConfig
from premover_data.stages.rollout import RolloutConfig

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
def demos(
    out: Out = Path("data/demos"),
    suites: Annotated[str, typer.Option(help="LIBERO suites, comma-separated.")] = ",".join(DemosConfig.suites),
    tasks: Annotated[str, typer.Option(help="Task indices within each suite (benchmark order), e.g. 0,2-4.")] = (
        ",".join(map(str, DemosConfig.tasks))),
    demos_per_task: Annotated[int, typer.Option(min=1, help="Demos per task; demo i starts from init state i.")] = (
        DemosConfig.demos_per_task),
    steps: Annotated[int, typer.Option(min=10, help="Recorded steps per demo (after LIBERO's 5 dropped).")] = (
        DemosConfig.steps),
    seed: Seed = DemosConfig.seed,
    workers: Workers = 1,
    executor: ExecutorOption = Executor.local,
    ray_address: RayAddress = RayOptions.address,
    ray_actors: RayActors = RayOptions.actors,
    ray_cpus: RayCpus = RayOptions.cpus,
    ray_gpus: RayGpus = RayOptions.gpus,
) -> None:
    """Synthesize demos in real LIBERO scenes with a scripted grasp-and-lift policy.

    Writes OUT/<suite>/<task>_demo.hdf5 in the released LIBERO layout, OUT/manifest.yaml (sizes, sha256, split)
    and OUT/meta/info.json. Re-running skips tasks already made with the same parameters.
    """
    from premover_data import api

    config = DemosConfig(suites=str_list(suites), tasks=int_list(tasks), demos_per_task=demos_per_task,
                         steps=steps, seed=seed)
    _print(api.make_demos(config, out, workers=workers, executor=executor,
                          ray=RayOptions(ray_address, ray_actors, ray_cpus, ray_gpus)))


@app.command()
def replay(
    files: Annotated[Optional[list[Path]], typer.Argument(help="Demo HDF5 files; default: the manifest's.")] = None,
    manifest: Annotated[Optional[Path], typer.Option(help="Manifest of inputs and split rule (used when no FILES "
                                                         "are given).")] = Path("data/demos/manifest.yaml"),
    out: Out = Path("data/frames"),
    frame_stride: Annotated[int, typer.Option(min=1, help="Replay every N-th recorded step.")] = (
        ReplayConfig.frame_stride),
    render_size: Annotated[int, typer.Option(help="Render resolution (LIBERO's 256; a multiple of 16).")] = (
        ReplayConfig.render_size),
    image_size: Annotated[int, typer.Option(help="Stored RGB size, the backbone's input.")] = ReplayConfig.image_size,
    mask_threshold: Annotated[float, typer.Option(help="Patch coverage at which a patch is a target patch.")] = (
        ReplayConfig.mask_threshold),
    orientation: Annotated[Orientation, typer.Option(help="policy (robosuite's obs rotated 180 degrees, as pi0.5's "
                                                          "LIBERO policies see it), upright or robosuite.")] = (
        ReplayConfig.orientation),
    resize: Annotated[Resize, typer.Option(help="256 -> 224 as the checkpoint's prompt format was trained: openpi "
                                                "(PIL bilinear, antialiased, as openpi's LIBERO client) or lerobot "
                                                "(bilinear without antialiasing, as LeRobot's pi05). Recorded in "
                                                "meta/info.json; cache-hidden warns on a mismatch.")] = (
        ReplayConfig.resize),
    demos_per_shard: Annotated[int, typer.Option(min=1, help="Demos per Parquet shard.")] = (
        ReplayConfig.demos_per_shard),
    fidelity_frames: Annotated[int, typer.Option(min=0, help="Frames per demo re-rendered against the stored "
                                                             "images (0: off).")] = ReplayConfig.fidelity_frames,
    asset_root: Annotated[Optional[list[Path]], typer.Option(
        help="A folder of assets (the part of a recorded path after /assets/) searched before $PREMOVER_ASSET_ROOTS "
             "and the packaged roots, e.g. VLA-Arena's asset tree; repeatable.")] = None,
    scene_from: Annotated[Optional[str], typer.Option(
        help="For demos that store no model_file (VLA-Arena no-noops): a LIBERO-layout file of the same task whose "
             "scene to borrow, or bddl (LIBERO's build from the BDDL); such frames are flagged.")] = None,
    keep_guessed_poses: Annotated[bool, typer.Option(
        help="Keep (flagged in the `scene` column) or drop the frames of scenes whose fixture poses are not the "
             "demo's own (--scene-from, a fresh LIBERO reset).")] = ReplayConfig.keep_guessed_poses,
    splits: Splits = ",".join(ReplayConfig.splits),
    workers: Workers = 1,
    executor: ExecutorOption = Executor.local,
    ray_address: RayAddress = RayOptions.address,
    ray_actors: RayActors = RayOptions.actors,
    ray_cpus: RayCpus = RayOptions.cpus,
    ray_gpus: RayGpus = RayOptions.gpus,
) -> None:
    """Replay demo states in segmentation-enabled MuJoCo: both cameras as the policy sees them, target masks on
    the 16x16 patch grid, into OUT/data/shard-NNNNN.parquet, OUT/meta/info.json and OUT/meta/report.json.

    Prints the demos, frames and (frame, prefix) pairs it will make before starting. Resumable: a re-run skips
    shards already written with the same inputs and parameters. A bad demo is reported in one line and skipped; the
    others are replayed.
    """
    from premover_data import api

    config = ReplayConfig(render_size=render_size, image_size=image_size, frame_stride=frame_stride,
                          mask_threshold=mask_threshold, orientation=orientation, resize=resize,
                          demos_per_shard=demos_per_shard, fidelity_frames=fidelity_frames, asset_roots=tuple(map(str, asset_root or ())),
                          scene_from=scene_from, keep_guessed_poses=keep_guessed_poses, splits=str_list(splits))
    _print(api.replay(out, config, manifest=None if files else manifest, files=files or [], workers=workers,
                      executor=executor, ray=RayOptions(ray_address, ray_actors, ray_cpus, ray_gpus)))


@app.command()
def prefixes(
    frames: Annotated[Path, typer.Argument(help="A replay output folder.")] = Path("data/frames"),
    out: Out = Path("data/prefixes"),
    instruction: Annotated[InstructionSource, typer.Option(
        help="Which instruction to cut: policy (the benchmark's prompt: LIBERO's from the task name, VLA-Arena's "
             "BDDL), bddl (BDDL's :language) or stored (the demo's own).")] = PrefixesConfig.instruction,
    seed: Seed = PrefixesConfig.seed,
    readiness: Annotated[Readiness, typer.Option(
        help="Where the label turns: identified (once the prefix singles the primary target out of the other "
             "instances of its category in the scene: the end of its referring expression, 'the black bowl between "
             "the plate and the ramekin'; where it is named when the scene holds no look-alike) or named (once it "
             "names the target's category: the paper's literal rule).")] = PrefixesConfig.readiness,
    workers: Workers = 1,
) -> None:
    """Four word-level prefixes per frame with readiness labels, into OUT/data/shard-NNNNN.parquet.

    A prefix is labelled ready (y = 1, focus loss applies) iff it has reached the word where the --readiness rule
    turns: where the task's primary target (the manipulated object) is identified among its look-alikes, or where
    it is named. OUT/meta/report.json has the label balance per suite and, per task, the referent, its look-alikes
    and both words; OUT/meta/emergence.png shows both words per task.
    """
    from premover_data import api

    _print(api.prefixes(frames, out, PrefixesConfig(instruction=instruction, seed=seed, readiness=readiness),
                        workers=workers))


@app.command("cache-hidden")
def cache_hidden(
    frames: Annotated[Path, typer.Argument(help="A replay output folder.")] = Path("data/frames"),
    prefixes: Annotated[Path, typer.Argument(help="A prefixes output folder.")] = Path("data/prefixes"),
    checkpoint: Annotated[str, typer.Option(help="pi05 checkpoint: a local directory or a hub id.")] = (
        CacheConfig.checkpoint),
    out: Out = Path("data/hidden"),
    layer: Annotated[int, typer.Option(help="Language-model layer k: the output of language_model.layers[k].")] = (
        CacheConfig.layer),
    prompt_format: Annotated[PromptFormat, typer.Option(help="auto (the checkpoint's own: lerobot when it carries "
                                                             "LeRobot's saved pi05 preprocessor; refused when it "
                                                             "looks LeRobot-trained without it; else openpi, or "
                                                             "openpi_state where its openpi_config.json says "
                                                             "discrete_state_input), openpi (text only, as openpi's "
                                                             "pi05_libero), openpi_state (openpi's pi05 default: "
                                                             "text and the 256-bin state normalised with its "
                                                             "norm_stats.json) or lerobot (text and the 256-bin "
                                                             "state, built by the checkpoint's own LeRobot "
                                                             "preprocessor). A forced format that disagrees with "
                                                             "the checkpoint is warned about.")] = (
        CacheConfig.prompt_format),
    batch_size: Annotated[int, typer.Option(min=1, help="(frame, prefix) pairs per forward.")] = CacheConfig.batch_size,
    device: Device = (
        CacheConfig.device),
    dtype: Annotated[str, typer.Option(help="auto (LeRobot's bfloat16 policy on GPU: vision tower, projector and "
                                            "norms stay float32; float32 on CPU), bfloat16, float32.")] = (
        CacheConfig.dtype),
    attention: Annotated[Attention, typer.Option(help="eager (as LeRobot's pi05 runs the prefix at inference) or "
                                                      "sdpa (faster; equal to float tolerance).")] = (
        CacheConfig.attention),
    splits: Splits = ",".join(CacheConfig.splits),
    threads: Threads = CacheConfig.threads,
    workers: Workers = 1,
    executor: ExecutorOption = Executor.local,
    ray_address: RayAddress = RayOptions.address,
    ray_actors: RayActors = RayOptions.actors,
    ray_cpus: RayCpus = RayOptions.cpus,
    ray_gpus: RayGpus = RayOptions.gpus,
) -> None:
    """Run the frozen pi0.5 backbone over every (frame, prefix) pair and cache layer-k hidden states: image patches
    and the prefix's own tokens, into OUT/data/shard-NNNNN.safetensors with OUT/index/shard-NNNNN.parquet.

    Prints the projected size first and refuses to start when the disk cannot hold it. Refuses, in one line, a
    checkpoint whose weights do not cover every parameter of LeRobot's pi05 (LeRobot itself would go on with random
    weights). The backbone identity recorded is the sha256 of the weight file loaded. Resumable like replay.
    """
    from premover_data import api

    config = CacheConfig(checkpoint=checkpoint, layer=layer, prompt_format=prompt_format, batch_size=batch_size,
                         device=device, dtype=dtype, attention=attention, splits=str_list(splits), threads=threads)
    _print(api.cache_hidden(frames, prefixes, out, config, workers=workers, executor=executor,
                            ray=RayOptions(ray_address, ray_actors, ray_cpus, ray_gpus)))


@app.command("train-heads")
def train_heads(
    hidden: Annotated[Path, typer.Argument(help="A cache-hidden output folder.")] = Path("data/hidden"),
    frames: Annotated[Path, typer.Argument(help="The replay output the cache was built from (target masks).")] = Path(
        "data/frames"),
    out: Out = Path("data/heads"),
    epochs: Annotated[int, typer.Option(min=1)] = TrainConfig.epochs,
    batch_size: Annotated[int, typer.Option(min=1)] = TrainConfig.batch_size,
    lr: Annotated[float, typer.Option(help="AdamW learning rate (the paper: 1e-4).")] = TrainConfig.lr,
    weight_decay: Annotated[float, typer.Option()] = TrainConfig.weight_decay,
    seed: Seed = TrainConfig.seed,
    train_split: Annotated[str, typer.Option()] = TrainConfig.train_split,
    eval_split: Annotated[str, typer.Option(help="Evaluated after every epoch.")] = TrainConfig.eval_split,
    device: Device = (
        TrainConfig.device),
    threads: Threads = TrainConfig.threads,
) -> None:
    """Train f_img, f_lang and tau on the cache (read through memory maps, a batch ahead of the compute; a bfloat16
    cache feeds float32 heads): OUT/heads.safetensors,
    OUT/config.json (every hyperparameter, the cache's identity, the package source's sha256), OUT/metrics.json
    (dvc metrics)
    and OUT/plots/curves.json (dvc plots)."""
    from premover_data import api

    config = TrainConfig(epochs=epochs, batch_size=batch_size, lr=lr, weight_decay=weight_decay, seed=seed,
                         train_split=train_split, eval_split=eval_split, device=device, threads=threads)
    typer.echo(api.train_heads(hidden, frames, out, config).headline)


@app.command()
def evaluate(
    heads: Annotated[Path, typer.Argument(help="heads.safetensors from train-heads.")] = Path(
        "data/heads/heads.safetensors"),
    hidden: Annotated[Path, typer.Argument(help="The cache-hidden folder.")] = Path("data/hidden"),
    frames: Annotated[Path, typer.Argument(help="The replay folder (masks, images).")] = Path("data/frames"),
    prefixes: Annotated[Path, typer.Argument(help="The prefixes folder (word counts, emergence).")] = Path(
        "data/prefixes"),
    out: Out = Path("data/eval"),
    split: Annotated[str, typer.Option(help="evaluation or calibration.")] = EvaluateConfig.split,
    top_k: Annotated[int, typer.Option(min=1, help="K of precision at K.")] = EvaluateConfig.top_k,
    device: Device = (
        EvaluateConfig.device),
    threads: Threads = EvaluateConfig.threads,
) -> None:
    """Measure trained heads on held-out episodes: focus IoU, AUROC and precision at K against the target masks,
    readiness accuracy and F1, the commit point against the referent's emergence, and the seconds the gate saves
    on the streaming timeline (one token every 12 simulator steps at ~13 Hz), over all frames and over each
    episode's first frame (the idle initial scene the gate sees at deployment). OUT/metrics.json, OUT/focus.png."""
    from premover_data import api

    metrics = api.evaluate(heads, hidden, frames, prefixes, out, EvaluateConfig(split=split, top_k=top_k,
                                                                                    device=device, threads=threads))
    typer.echo(f"{metrics.headline}; {out / 'metrics.json'}")


@app.command()
def rollout(
    heads: Annotated[Path, typer.Argument(help="heads.safetensors from train-heads (its config.json beside it).")] = (
        Path("data/heads/heads.safetensors")),
    checkpoint: Annotated[str, typer.Option(help="The pi05 checkpoint the heads were trained on.")] = (
        RolloutConfig.checkpoint),
    out: Out = Path("data/rollout"),
    suite: Annotated[str, typer.Option(help="A LIBERO suite, or a VLA-Arena suite as <suite>/level_<n> (level 1 "
                                            "when not named; either generation's suite name).")] = (
        RolloutConfig.suite),
    simulator: Annotated[Simulator, typer.Option(help="auto: the benchmark's own (VLA-Arena's in its own process "
                                                      "and venv: premover-data setup-arena); vla_arena also runs "
                                                      "LIBERO's tasks.")] = Simulator.auto,
    tasks: Annotated[str, typer.Option(help="Task indices in the suite, e.g. 0-9.")] = "0",
    episodes: Annotated[str, typer.Option(help="Episode indices, e.g. 15-49 (the paper's evaluation; 10-14 its "
                                               "calibration): LIBERO's i-th initial state, VLA-Arena's one state "
                                               "seeded 7 + i.")] = (
        "15-49"),
    protocol: Annotated[str, typer.Option(help="full (idle until the whole prompt is visible), naive (act on "
                                               "whatever has arrived), premover (the readiness gate and the "
                                               "focus-map injection), and the ablations gate (the gate alone) and "
                                               "inject (the injection alone).")] = ",".join(RolloutConfig.protocols),
    alpha: Annotated[str, typer.Option(help="Injection floor: w = alpha + (1 - alpha) p; 1 turns it off. Several "
                                            "(0,0.1,...,1) sweep it: OUT/calibration.json holds each value's "
                                            "success and the chosen one (highest success), calibration.png the "
                                            "curve, and Table 1 reports the chosen one.")] = "0.2",
    top_k: Annotated[str, typer.Option(help="K of the readiness score (empty: the heads' trained K); several "
                                            "sweep it with alpha.")] = "",
    calibration: Annotated[str, typer.Option(help="A calibration sweep's OUT/calibration.json: its chosen alpha "
                                                  "and K replace --alpha and --top-k.")] = "",
    videos: Annotated[int, typer.Option(min=0, help="Film the first N episodes of each task under every protocol: "
                                                    "OUT/videos/shard-NNNNN.mp4 (the same shard's Parquet row), "
                                                    "the focus map p >= 0.8 tinted, the typed prefix as caption.")]
    = 0,
    steps_per_token: Annotated[int, typer.Option(min=0, help="Simulator steps per revealed token (the paper: 12, "
                                                            "52.24 WPM at ~13 Hz); the first token is revealed at "
                                                            "step 0; 0: the whole prompt from step 0, as the "
                                                            "benchmarks' own evaluations give it.")] = (
        RolloutConfig.steps_per_token),
    replan_steps: Annotated[int, typer.Option(min=0, help="Actions executed per predicted chunk; 0: the "
                                                          "checkpoint's own evaluation's (openpi's client: 5; "
                                                          "LeRobot: the config's n_action_steps).")] = (
        RolloutConfig.replan_steps),
    max_steps: Annotated[int, typer.Option(min=0, help="The acting budget: every protocol's horizon is the "
                                                      "prompt's typing window plus this; 0: the suite's (LIBERO: "
                                                      "openpi's 220, 280, 300, 520, 400; VLA-Arena: its "
                                                      "evaluator's 300, 600 for long_horizon above level 0).")] = (
        RolloutConfig.max_steps),
    norm_stats: Annotated[str, typer.Option(help="openpi's norm_stats.json, to un-normalise an openpi-converted "
                                                 "checkpoint's actions (default: the checkpoint's own: LeRobot's "
                                                 "saved postprocessor, or norm_stats.json / "
                                                 "assets/<asset_id>/norm_stats.json beside the weights).")] = "",
    commit_on_full_prompt: Annotated[bool, typer.Option(help="A gated protocol (premover, gate) whose readiness "
                                                             "is still below tau when the whole prompt is visible "
                                                             "commits there, as full does. Default: it keeps "
                                                             "waiting, the paper's rule; its never-committed "
                                                             "episodes are counted in Table 1.")] = False,
    render_every_step: Annotated[bool, typer.Option(help="Render both cameras at every simulator step, as openpi's "
                                                         "client and VLA-Arena's evaluator do. Default: only the "
                                                         "steps whose observation is read (a policy forward, a "
                                                         "filmed frame): the same episodes, bit for bit, "
                                                         "2.3-3.5x the episodes/s on a CPU.")] = False,
    seed: Seed = RolloutConfig.seed,
    device: Device = RolloutConfig.device,
    threads: Threads = RolloutConfig.threads,
    workers: Workers = 1,
    executor: ExecutorOption = Executor.local,
    ray_address: RayAddress = RayOptions.address,
    ray_actors: RayActors = RayOptions.actors,
    ray_cpus: RayCpus = RayOptions.cpus,
    ray_gpus: RayGpus = RayOptions.gpus,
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

    config = RolloutConfig(checkpoint=checkpoint, suite=suite, tasks=int_list(tasks), episodes=int_list(episodes),
                           protocols=str_list(protocol), alpha=float_list(alpha), top_k=int_list(top_k),
                           calibration=calibration, videos=videos, steps_per_token=steps_per_token,
                           replan_steps=replan_steps, max_steps=max_steps, norm_stats=norm_stats,
                           commit_on_full_prompt=commit_on_full_prompt, render_every_step=render_every_step,
                           seed=seed, device=device, simulator=simulator, threads=threads)
    _print(api.rollout(heads, out, config, workers=workers, executor=executor,
                       ray=RayOptions(ray_address, ray_actors, ray_cpus, ray_gpus)))


@app.command()
def backbone(
    out: Out = Path("data/backbone"),
    seed: Seed = 0,
    demos: Annotated[Optional[Path], typer.Option(
        help="A folder of LIBERO-layout demo files: openpi's action and state statistics (norm_stats.json) are "
             "computed from them and written beside the weights, so the rollout un-normalises the tiny policy's "
             "actions as an openpi checkpoint's.")] = None,
) -> None:
    """Write the embedded default backbone: a tiny random-init pi05 of LeRobot's exact architecture (small widths,
    the same 18 layers), as a checkpoint directory that loads like a real one."""
    from premover_data import api

    typer.echo(str(api.make_backbone(out, seed=seed, demos=demos)))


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
    frames: Annotated[Path, typer.Argument(help="A replay output folder.")] = Path("data/frames"),
    out: Annotated[Optional[Path], typer.Option("--out", help="PNG to write (default: FRAMES/meta/frames.png).")] = (
        None),
    count: Annotated[int, typer.Option(min=1, help="Frames to show, spread over the dataset.")] = 4,
) -> None:
    """PNG grid of a few frames: per view the RGB, the target coverage per patch, the patch mask over the RGB."""
    from premover_data import api

    typer.echo(str(api.show_frames(frames, out or frames / "meta" / "frames.png", count)))


def main(argv: list[str] | None = None) -> None:
    """The entry point: `--debug` anywhere on the line (before or after the command) shows the traceback of an error
    the user would see as one line; either way such an error exits 2."""
    import traceback

    args = list(sys.argv[1:] if argv is None else argv)
    settings = Settings(debug="--debug" in args)
    try:
        app(args=[a for a in args if a != "--debug"], obj=settings)
    except PremoverError as exc:
        if settings.debug:
            traceback.print_exc()
        typer.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_USAGE)


if __name__ == "__main__":
    main()
