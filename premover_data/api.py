"""The functions the CLI calls, one per command, usable from Python as they are: each only builds its stage (or
calls its module) and runs it. The work lives in the stage's own module, which is what a DVC stage depends on, so
a change here or in cli/ re-runs nothing (tests/test_architecture.py: no branch or loop here)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

from premover_data.executors import Executor, RayOptions
from premover_data.manifest import FileCheck
from premover_data.stages.base import Report, run_stage


def demos(out: Path, config, workers: int = 1, executor: str = Executor.local,
               ray: RayOptions | None = None, force: bool = False) -> Report:
    """Synthesize demos per task (resumable), and out/manifest.yaml listing them."""
    from premover_data.stages.demos import DemosStage

    return run_stage(DemosStage(config, out), executor=executor, workers=workers, ray=ray, force=force)


def verify(manifest_path: Path, out: Path | None = None, root: Path | None = None) -> list[FileCheck]:
    """Check a manifest's files (under `root` when given, else its own root); never rewrites it. With `out`, write
    there the manifest of the files present and good, each pinned: a user's subset of a benchmark."""
    from premover_data.stages.verify import verify as run

    return run(Path(manifest_path), out, root)


def inspect_demos(paths: list[Path]) -> Iterator[tuple[Path, list, list]]:
    """Read demo files with every check the stages make (images included); yields (path, demos, problems)."""
    from premover_data.sources.read import read_demos

    return ((path, *read_demos(path, images=True)) for path in paths)


def replay(out: Path, config, files: list[Path] = (), manifest: Path | None = None, workers: int = 1,
           executor: str = Executor.local, ray: RayOptions | None = None, force: bool = False) -> Report:
    """Replay demos into frame shards under `out` (resumable), with meta/info.json and meta/report.json."""
    from premover_data.stages.replay import ReplayStage

    return run_stage(ReplayStage(config, out, manifest, files), executor=executor, workers=workers, ray=ray,
                     force=force)


def prefixes(frames: Path, out: Path, config, workers: int = 1, executor: str = Executor.local,
             ray: RayOptions | None = None, force: bool = False) -> Report:
    """Four prefixes per frame with readiness labels, one shard per frames shard."""
    from premover_data.stages.prefixes import PrefixesStage

    return run_stage(PrefixesStage(config, out, frames), executor=executor, workers=workers, ray=ray, force=force)


def cache_hidden(frames: Path, prefixes: Path, out: Path, config, workers: int = 1,
                 executor: str = Executor.local, ray: RayOptions | None = None, force: bool = False) -> Report:
    """Hidden states of every (frame, prefix) pair at one layer, sharded and resumable; refuses to start when the
    projected size exceeds the free disk space."""
    from premover_data.stages.cache_hidden import CacheStage

    return run_stage(CacheStage(config, out, frames, prefixes), executor=executor, workers=workers, ray=ray,
                     force=force)


def rollout(heads: Path, out: Path, config, workers: int = 1, executor: str = Executor.local,
            ray: RayOptions | None = None, force: bool = False) -> Report:
    """Streaming rollouts in LIBERO under the configured protocols, one episode per job, resumable."""
    from premover_data.stages.rollout import RolloutStage

    return run_stage(RolloutStage(config, out, heads), executor=executor, workers=workers, ray=ray, force=force)


def speech(out: Path, config, workers: int = 1, executor: str = Executor.local,
           ray: RayOptions | None = None, force: bool = False) -> Report:
    """Every instruction of the chosen suites spoken and recognised as a stream, one shard per suite, resumable."""
    from premover_data.stages.speech import SpeechStage

    return run_stage(SpeechStage(config, out), executor=executor, workers=workers, ray=ray, force=force)


def make_backbone(out: Path, seed: int = 0, demos: Path | None = None, force: bool = False,
                  backbone: str = "pi05") -> Path:
    """The embedded default backbone: a seeded tiny random-init pi05 checkpoint directory; with `demos` (a folder
    of LIBERO-layout demo files), openpi's action and state statistics computed from them beside it, as a
    checkpoint converted from openpi carries its training data's. `backbone="groot"`: a tiny random-init
    GR00T-N1.7 in NVIDIA's raw checkpoint layout, its statistics.json from `demos`."""
    from premover_data.backbones.options import Backbone
    from premover_data.stages.backbone import make_backbone as make

    return make(Path(out), seed, demos, force, Backbone(backbone))


def train_heads(hidden: Path, frames: Path, out: Path, config, prefixes: Path | None = None, force: bool = False):
    """Train Premover's heads on the cache; heads.safetensors, config.json, metrics.json, plots/curves.json. A recipe
    v2 cache needs the prefixes it was built from."""
    from tqdm import tqdm

    from premover_data.stages.train_heads import train

    return train(hidden, frames, out, config, prefixes_dir=prefixes, force=force,
                 progress=lambda total: tqdm(total=total, desc="train-heads", unit="sample"))


def evaluate(heads: Path, hidden: Path, frames: Path, prefixes: Path, out: Path, config, force: bool = False):
    """Focus-map and readiness quality of trained heads on a split; metrics.json and focus.png under `out`."""
    from premover_data.stages.evaluate import evaluate as run

    return run(Path(heads), Path(hidden), Path(frames), Path(prefixes), Path(out), config, force)


def show_rates(sweep_dir: Path, out: Path) -> tuple[Path, Path]:
    """The rate sweep's rates.json and rates.png from rollouts at several word rates (show.py)."""
    from premover_data.show import rate_sweep_files

    return rate_sweep_files(Path(sweep_dir), Path(out))


def show_frames(frames_dir: Path, out: Path, count: int = 4) -> Path:
    """A PNG grid of a few frames: RGB, target coverage, the patch mask over the RGB, per view; `out` a new file or
    a picture (never another kind of file)."""
    from premover_data.show import frames_picture

    return frames_picture(Path(frames_dir), Path(out), count)


def show_tables(folders: list[Path], out: Path, title: str = "Table 2", conditions: tuple[str, ...] = ()
                ) -> list[Path]:
    """The revision's tables (Table 2's layout, Wall per suite, Figure 1's waiting share) from rollout folders,
    those of `conditions` alone where given: tables.json, tables.md and tables.png under `out` (tables.py)."""
    from premover_data.tables import write_tables

    return write_tables([Path(f) for f in folders], Path(out), title, tuple(conditions))
