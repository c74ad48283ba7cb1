"""The functions the CLI calls, one per command, each a few lines over the stage protocol (`stages/base.py`);
usable from Python as they are."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

from premover_data.executors import Executor, RayOptions
from premover_data.manifest import FileCheck
from premover_data.stages.base import Report, run_stage


def make_demos(config, out: Path, workers: int = 1, executor: str = Executor.local,
               ray: RayOptions | None = None, force: bool = False) -> Report:
    """Synthesize demos per task (resumable), and out/manifest.yaml listing them."""
    from premover_data.stages.demos import DemosStage

    return run_stage(DemosStage(config, out), executor=executor, workers=workers, ray=ray, force=force)


def verify(manifest_path: Path, out: Path | None = None, root: Path | None = None) -> list[FileCheck]:
    """Check a manifest's files (under `root` when given, else its own root); never rewrites it. With `out`, write
    there the manifest of the files present and good, each pinned: a user's subset of a benchmark."""
    import os
    from dataclasses import replace

    from premover_data.errors import ManifestError
    from premover_data.manifest import is_manifest, load_manifest, present_manifest, verify_manifest
    from premover_data.stages.outputs import check_file_out

    manifest = load_manifest(manifest_path)
    if root is not None:
        manifest = replace(manifest, root=os.path.relpath(root, manifest.source.parent))
    if out is None:
        return verify_manifest(manifest, pin=False)[1]
    if Path(out).resolve() == Path(manifest_path).resolve():
        raise ManifestError(f"--out {out}: the manifest checked; write the files present to another file")
    check_file_out(Path(out), "manifest", is_manifest)
    present, checks = present_manifest(manifest, Path(out))
    if not present.files:
        raise ManifestError(f"{manifest_path}: none of its {len(manifest.files)} files is under "
                            f"{manifest.root_dir} (e.g. {manifest.files[0].path if manifest.files else 'none listed'})"
                            f": put the downloaded files there, or name their folder with --root")
    present.save()
    return checks


def inspect_demos(paths: list[Path]) -> Iterator[tuple[Path, list, list]]:
    """Read demo files with every check the stages make (images included); yields (path, demos, problems)."""
    from premover_data.sources.read import read_demos

    for path in paths:
        demos, problems = read_demos(path, images=True)
        yield path, demos, problems


def replay_inputs(manifest: Path | None, files: list[Path]) -> tuple[list[tuple[Path, str]], dict | None, list]:
    """(path, sha256) of each input, the manifest's split rule (None: each benchmark's own), and the manifest's
    files refused (missing, or changed since pinned: `manifest.checked_input`) as problems."""
    from premover_data.errors import DemoProblem
    from premover_data.io import sha256_file
    from premover_data.manifest import checked_input, load_manifest

    if manifest is None:
        return [(Path(p), sha256_file(p) if Path(p).is_file() else "missing") for p in files], None, []
    m = load_manifest(manifest)
    inputs, refused = [], []
    for path, entry in zip(m.file_paths(), m.files):
        digest, problem = checked_input(entry, path)
        if problem:
            refused.append(DemoProblem(path, None, problem))
        else:
            inputs.append((path, digest))
    return inputs, m.split, refused


def replay(out: Path, config, manifest: Path | None = None, files: list[Path] = (), workers: int = 1,
           executor: str = Executor.local, ray: RayOptions | None = None, force: bool = False) -> Report:
    """Replay demos into frame shards under `out` (resumable), with meta/info.json and meta/report.json."""
    from dataclasses import replace

    from premover_data.sim.scene import user_asset_roots
    from premover_data.stages.replay import ReplayStage

    config = replace(config, asset_roots=user_asset_roots(config.asset_roots))
    inputs, split_rule, refused = replay_inputs(manifest, list(files))
    return run_stage(ReplayStage(config, out, inputs, split_rule, refused, manifest), executor=executor,
                     workers=workers, ray=ray, force=force)


def prefixes(frames_dir: Path, out: Path, config, workers: int = 1, executor: str = Executor.local,
             ray: RayOptions | None = None, force: bool = False) -> Report:
    """Four prefixes per frame with readiness labels, one shard per frames shard."""
    from premover_data.stages.prefixes import PrefixesStage

    return run_stage(PrefixesStage(config, out, frames_dir), executor=executor, workers=workers, ray=ray, force=force)


def cache_hidden(frames_dir: Path, prefixes_dir: Path, out: Path, config, workers: int = 1,
                 executor: str = Executor.local, ray: RayOptions | None = None, force: bool = False) -> Report:
    """Hidden states of every (frame, prefix) pair at one layer, sharded and resumable; refuses to start when the
    projected size exceeds the free disk space."""
    from premover_data.stages.cache_hidden import CacheStage

    return run_stage(CacheStage(config, out, frames_dir, prefixes_dir), executor=executor, workers=workers, ray=ray,
                     force=force)


def rollout(heads_file: Path, out: Path, config, workers: int = 1, executor: str = Executor.local,
            ray: RayOptions | None = None, force: bool = False) -> Report:
    """Streaming rollouts in LIBERO under the configured protocols, one episode per job, resumable."""
    from premover_data.stages.rollout import RolloutStage

    return run_stage(RolloutStage(config, out, heads_file), executor=executor, workers=workers, ray=ray, force=force)


def speech(out: Path, config, workers: int = 1, executor: str = Executor.local,
           ray: RayOptions | None = None, force: bool = False) -> Report:
    """Every instruction of the chosen suites spoken and recognised as a stream, one shard per suite, resumable."""
    from premover_data.stages.speech import SpeechStage

    return run_stage(SpeechStage(config, out), executor=executor, workers=workers, ray=ray, force=force)


def make_backbone(out: Path, seed: int = 0, demos: Path | None = None, force: bool = False) -> Path:
    """The embedded default backbone: a seeded tiny random-init pi05 checkpoint directory; with `demos` (a folder
    of LIBERO-layout demo files), openpi's action and state statistics computed from them beside it, as a
    checkpoint converted from openpi carries its training data's."""
    from premover_data.backbones.actions import norm_stats_from
    from premover_data.backbones.tiny import make_tiny_checkpoint
    from premover_data.sources.libero import proprio_and_actions

    import numpy as np

    from premover_data.errors import ConfigError
    from premover_data.stages.outputs import BACKBONE, check_out

    check_out(out, BACKBONE, [demos] if demos is not None else [], force)
    stats = None
    if demos is not None:
        files = sorted(Path(demos).rglob("*.hdf5"))
        if not files:
            raise ConfigError(f"--demos {demos}: no .hdf5 demo files to compute the action statistics from")
        pairs = [proprio_and_actions(f) for f in files]
        stats = norm_stats_from(np.concatenate([s for s, _ in pairs]), np.concatenate([a for _, a in pairs]))
    return make_tiny_checkpoint(Path(out), seed=seed, norm_stats=stats)


def train_heads(hidden_dir: Path, frames_dir: Path, out: Path, config, prefixes_dir: Path | None = None,
                force: bool = False):
    """Train Premover's heads on the cache; heads.safetensors, config.json, metrics.json, plots/curves.json. A recipe
    v2 cache needs the prefixes it was built from."""
    from tqdm import tqdm

    from premover_data.stages.train_heads import train

    return train(hidden_dir, frames_dir, out, config,
                 progress=lambda total: tqdm(total=total, desc="train-heads", unit="sample"), prefixes_dir=prefixes_dir,
                 force=force)


def evaluate(heads_file: Path, hidden_dir: Path, frames_dir: Path, prefixes_dir: Path, out: Path, config,
             force: bool = False):
    """Focus-map and readiness quality of trained heads on a split; metrics.json and focus.png under `out`."""
    from premover_data.stages.evaluate import evaluate as run

    return run(Path(heads_file), Path(hidden_dir), Path(frames_dir), Path(prefixes_dir), Path(out), config, force)


def show_rates(sweep_dir: Path, out: Path) -> tuple[Path, Path]:
    """The rate sweep's rates.json and rates.png from rollouts at several word rates (show.py)."""
    from premover_data.show import rate_sweep_files

    return rate_sweep_files(Path(sweep_dir), Path(out))


def show_frames(frames_dir: Path, out: Path, count: int = 4) -> Path:
    """A PNG grid of a few frames: RGB, target coverage, the patch mask over the RGB, per view; `out` a new file or
    a picture (never another kind of file)."""
    from premover_data.errors import ConfigError

    from premover_data.show import frames_grid
    from premover_data.stages.outputs import check_file_out, is_png

    if Path(out).suffix != ".png":
        raise ConfigError(f"--out {out}: a picture's name ends in .png")
    check_file_out(Path(out), "PNG picture", is_png)
    return frames_grid(Path(frames_dir), Path(out), count)
