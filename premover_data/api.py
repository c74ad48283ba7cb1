"""The functions the CLI calls, one per command; usable from Python as they are."""

from __future__ import annotations

from dataclasses import asdict, dataclass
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


@dataclass(frozen=True)
class ReplayResult:
    out: Path
    shards: int
    skipped: int
    frames: int
    demos: int
    problems: list[dict]
    frames_per_second: float


def _inputs(manifest: Path | None, files: list[Path]) -> tuple[list[tuple[Path, str]], dict | None]:
    """(path, sha256) of each input, and the manifest's split rule (None: each benchmark's own). A manifest's
    pinned checksum is taken as it is (`premover-data verify` checks files against it); others are computed."""
    from premover_data.io import sha256_file

    def digest(path: Path, pinned: str | None = None) -> str:
        if pinned:
            return pinned
        return sha256_file(path) if path.is_file() else "missing"

    if manifest is not None:
        m = load_manifest(manifest)
        return [(p, digest(p, f.sha256)) for p, f in zip(m.file_paths(), m.files)], m.split
    return [(Path(p), digest(Path(p))) for p in files], None


def replay(out: Path, config, manifest: Path | None = None, files: list[Path] = (), workers: int = 1,
           executor: str = "local") -> ReplayResult:
    """Replay demos into frame shards under `out` (resumable), with meta/info.json and meta/report.json."""
    from premover_data import __version__, layout
    from premover_data.io import write_json_atomic
    from premover_data.schema import FRAMES
    from premover_data.stages import replay as stage
    from premover_data.stages.base import run_shards

    out = Path(out)
    inputs, split_rule = _inputs(manifest, list(files))
    jobs, problems = stage.plan(inputs, config, out, split_rule)
    results, elapsed, new_frames = run_shards(stage.run_shard, jobs, out, executor=executor, workers=workers,
                                              desc="replay", unit="frame", size=lambda j: j.frames,
                                              done_size=lambda r: r["rows"])
    stage.close_worker()
    problems += [p for r in results for p in r["problems"]]
    demos = [d for r in results for d in r["demos"]]
    fps = new_frames / elapsed if elapsed > 0 else 0.0
    write_json_atomic(out / layout.REPORT, {
        "frames": sum(r["rows"] for r in results), "demos": len(demos), "problems": problems,
        "shards": len(results), "skipped_shards": sum(r["skipped"] for r in results),
        "frames_this_run": new_frames, "seconds_this_run": round(elapsed, 2), "frames_per_second": round(fps, 2),
        "flagged_fidelity": [d["episode"] for d in demos if d.get("fidelity_ok") is False], "per_demo": demos})
    write_json_atomic(out / layout.INFO, {
        "stage": "replay", "version": __version__, "schema": {"name": FRAMES.name, "version": FRAMES.version,
                                                              "columns": list(FRAMES.names)},
        "templates": layout.templates(), "config": asdict(config), "split_rule": split_rule,
        "inputs": {str(p): digest for p, digest in inputs}, "shards": len(jobs),
        "rows": sum(r["rows"] for r in results), "resize": stage.RESIZE})
    return ReplayResult(out, len(results), sum(r["skipped"] for r in results), sum(r["rows"] for r in results),
                        len(demos), problems, fps)


@dataclass(frozen=True)
class PrefixesResult:
    out: Path
    rows: int
    frames: int
    skipped: int
    warnings: list[str]
    label_balance: dict[str, float]


def prefixes(frames_dir: Path, out: Path, config, workers: int = 1) -> PrefixesResult:
    """Four prefixes per frame with readiness labels, one shard per frames shard; meta/report.json with label
    balance per suite, referents per task and word-count coverage, and meta/emergence.png."""
    from premover_data import __version__, layout
    from premover_data.io import write_json_atomic
    from premover_data.schema import PREFIXES
    from premover_data.stages import prefixes as stage
    from premover_data.stages.base import run_shards

    frames_dir, out = Path(frames_dir), Path(out)
    jobs = stage.plan(frames_dir, config, out)
    results, _, _ = run_shards(stage.run_shard, jobs, out, workers=workers, desc="prefixes",
                               done_size=lambda r: 1)
    tasks, labels, seen = {}, {}, {}
    for r in results:
        tasks.update(r["tasks"])
        for suite, (neg, pos) in r["labels"].items():
            labels.setdefault(suite, [0, 0])
            labels[suite][0] += neg
            labels[suite][1] += pos
        for task, counts in r["counts_seen"].items():
            seen.setdefault(task, set()).update(counts)
    notes = sorted({w for r in results for w in r["warnings"]})
    balance = {suite: round(pos / max(neg + pos, 1), 4) for suite, (neg, pos) in sorted(labels.items())}
    uncovered = {task: sorted(set(range(1, tasks[task]["num_words"] + 1)) - counts) for task, counts in seen.items()}
    uncovered = {task: missing for task, missing in uncovered.items() if missing}
    if tasks:
        stage.emergence_histogram(tasks, out / "meta" / "emergence.png")
    write_json_atomic(out / layout.REPORT, {
        "rows": sum(r["rows"] for r in results), "frames": sum(r["frames"] for r in results),
        "label_balance_positive_fraction": balance, "labels_neg_pos": labels, "tasks": tasks,
        "warnings": notes, "word_counts_missing": uncovered})
    write_json_atomic(out / layout.INFO, {
        "stage": "prefixes", "version": __version__, "config": asdict(config),
        "schema": {"name": PREFIXES.name, "version": PREFIXES.version, "columns": list(PREFIXES.names)},
        "templates": layout.templates(), "inputs": {str(j.frames_file): j.sha256 for j in jobs},
        "shards": len(jobs), "rows": sum(r["rows"] for r in results)})
    return PrefixesResult(out, sum(r["rows"] for r in results), sum(r["frames"] for r in results),
                          sum(r["skipped"] for r in results), notes, balance)


@dataclass(frozen=True)
class CacheResult:
    out: Path
    pairs: int
    shards: int
    skipped: int
    projected_bytes: int
    samples_per_second: float


def cache_hidden(frames_dir: Path, prefixes_dir: Path, out: Path, config, executor: str = "local") -> CacheResult:
    """Hidden states of every (frame, prefix) pair at one layer, sharded and resumable; refuses to start when the
    projected size exceeds the free disk space."""
    import shutil

    import pyarrow.parquet as pq

    from premover_data import __version__, layout
    from premover_data.errors import PremoverError
    from premover_data.io import write_json_atomic
    from premover_data.schema import HIDDEN_INDEX
    from premover_data.stages import cache as stage
    from premover_data.stages.base import run_shards

    frames_dir, prefixes_dir, out = Path(frames_dir), Path(prefixes_dir), Path(out)
    jobs = stage.plan(frames_dir, prefixes_dir, config, out)
    encoder, _ = stage.encoder_for(config)
    texts = [t for j in jobs for t in pq.read_table(j.prefixes_file, columns=["prefix"])["prefix"].to_pylist()]
    mean_tokens = sum(len(encoder.tokenizer.encode(t, add_bos=False).ids) for t in set(texts)) / max(len(set(texts)), 1)
    itemsize = 2 if "16" in str(encoder.dtype) else 4
    image_tokens = 256 * min(2, len(encoder.image_keys))
    projected = stage.projected_bytes(jobs, image_tokens, encoder.width, itemsize, mean_tokens)
    out.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(out).free
    print(f"cache-hidden: {sum(j.pairs for j in jobs)} (frame, prefix) pairs x ({image_tokens} + ~{mean_tokens:.1f}) "
          f"tokens x {encoder.width} x {itemsize} B = {projected / 2**30:.2f} GiB projected, {free / 2**30:.1f} GiB free")
    if projected > free:
        raise PremoverError(f"{out}: the cache needs {projected / 2**30:.2f} GiB but only {free / 2**30:.2f} GiB is "
                            f"free; free space, or cache fewer frames (replay --frame-stride)")
    on_gpu = encoder.device.type == "cuda"
    results, elapsed, fresh = run_shards(stage.run_shard, jobs, out, executor=executor, desc="cache-hidden",
                                         unit="pair", size=lambda j: j.pairs, done_size=lambda r: r["rows"],
                                         num_gpus=1.0 if on_gpu else 0.0)
    rate = fresh / elapsed if elapsed > 0 and fresh else 0.0
    total_bytes = sum(r["bytes"] for r in results)
    pairs = sum(r["rows"] for r in results)
    write_json_atomic(out / layout.REPORT, {
        "pairs": pairs, "pairs_this_run": fresh, "seconds_this_run": round(elapsed, 2),
        "samples_per_second": round(rate, 3), "bytes": total_bytes,
        "bytes_per_sample": round(total_bytes / max(pairs, 1)), "projected_bytes": projected})
    write_json_atomic(out / layout.INFO, {
        "stage": "cache-hidden", "version": __version__, "config": asdict(config),
        "schema": {"name": HIDDEN_INDEX.name, "version": HIDDEN_INDEX.version, "columns": list(HIDDEN_INDEX.names)},
        "templates": layout.cache_templates(), "backbone": jobs[0].backbone if jobs else None,
        "tokenizer": encoder.tokenizer.name, "width": encoder.width, "image_tokens": image_tokens,
        "dtype": str(encoder.dtype), "inputs": {str(j.frames_file): j.inputs[0] for j in jobs} |
        {str(j.prefixes_file): j.inputs[1] for j in jobs}, "shards": len(jobs), "pairs": pairs})
    return CacheResult(out, pairs, len(results), sum(r["skipped"] for r in results), projected, rate)


def make_backbone(out: Path, seed: int = 0) -> Path:
    """The embedded default backbone: a seeded tiny random-init pi05 checkpoint directory."""
    from premover_data.backbones.tiny import make_tiny_checkpoint

    return make_tiny_checkpoint(Path(out), seed=seed)


def train_heads(hidden_dir: Path, frames_dir: Path, out: Path, config) -> dict:
    """Train Premover's heads on the cache; heads.safetensors, config.json, metrics.json, plots/curves.json."""
    from premover_data.stages import heads as stage

    samples = stage.CacheSamples(hidden_dir, frames_dir, config.train_split)
    with tqdm(total=len(samples) * config.epochs, desc="train-heads", unit="sample") as bar:
        return stage.train(hidden_dir, frames_dir, out, config, progress=bar.update)


def evaluate(heads_file: Path, hidden_dir: Path, frames_dir: Path, prefixes_dir: Path, out: Path, config) -> dict:
    """Focus-map and readiness quality of trained heads on a split; metrics.json and focus.png under `out`."""
    from premover_data.stages.evaluate import evaluate as run

    return run(Path(heads_file), Path(hidden_dir), Path(frames_dir), Path(prefixes_dir), Path(out), config)
