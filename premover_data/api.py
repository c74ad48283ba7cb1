"""The functions the CLI calls, one per command; usable from Python as they are."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from premover_data.executors.local import run_local
from premover_data.manifest import FileCheck, Manifest, load_manifest, verify_manifest
from premover_data.stages import demos as demos_stage


@dataclass(frozen=True)
class DemosResult:
    manifest: Manifest
    made: int
    skipped: int
    frames: int


def make_demos(config: demos_stage.DemosConfig, out: Path, workers: int = 1) -> DemosResult:
    """Synthesize demos per task (resumable: a task whose file and completion marker match is skipped)."""
    out = Path(out)
    jobs = demos_stage.plan(config, out)
    results = []
    with tqdm(total=len(jobs), desc="demos", unit="task") as bar:
        for result in run_local(demos_stage.synthesize_task, jobs, workers):
            results.append(result)
            bar.set_postfix_str(f"{result['suite']}/{result['task'][:30]}")
            bar.update()
    manifest = demos_stage.write_outputs(config, out, results)
    return DemosResult(manifest, made=sum(not r["skipped"] for r in results),
                       skipped=sum(r["skipped"] for r in results), frames=sum(r["frames"] for r in results))


def verify(manifest_path: Path, pin: bool = True) -> list[FileCheck]:
    """Check a manifest's files; pin (record size and sha256 of) the files that had none."""
    manifest = load_manifest(manifest_path)
    updated, checks = verify_manifest(manifest, pin=pin)
    if pin and updated != manifest:
        updated.save()
    return checks


def inspect_demos(paths: list[Path]):
    """Read demo files; yields (path, demos, problems) per file."""
    from premover_data.sources.demo import read_demos

    for path in paths:
        demos, problems = read_demos(path, images=False)
        yield path, demos, problems
