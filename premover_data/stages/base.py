"""What every stage shares: completion markers that carry content, and clean-up of a killed run's leftovers.

A unit of work (a task file, a shard) writes its outputs atomically, then its marker last. The marker records the
fingerprint of everything that produced the outputs (config, inputs' checksums, code version) and each output's
size; a unit is skipped only when its marker matches and its outputs are there, otherwise it is redone.
"""

from __future__ import annotations

import json
from pathlib import Path

from premover_data.io import write_json_atomic


def finished(marker: Path, fingerprint: str, root: Path) -> dict | None:
    """The marker's record if it matches `fingerprint` and every file it lists exists with its recorded size."""
    if not marker.is_file():
        return None
    try:
        record = json.loads(marker.read_text())
    except json.JSONDecodeError:
        return None
    if record.get("fingerprint") != fingerprint:
        return None
    for rel, size in record.get("outputs", {}).items():
        path = root / rel
        if not path.is_file() or path.stat().st_size != size:
            return None
    return record


def mark_finished(marker: Path, fingerprint: str, root: Path, outputs: list[Path], **record) -> dict:
    """Write the marker last: the fingerprint, each output's size (relative to `root`) and the stage's record."""
    full = {"fingerprint": fingerprint,
            "outputs": {str(p.relative_to(root)): p.stat().st_size for p in outputs}, **record}
    write_json_atomic(marker, full)
    return full


def remove_leftovers(out: Path) -> int:
    """Delete temporary files a killed run left (atomic writes use `.<name>.<pid>.tmp`)."""
    count = 0
    for tmp in out.rglob(".*.tmp"):
        tmp.unlink(missing_ok=True)
        count += 1
    return count


def remove_stale_shards(out: Path, keep: int) -> None:
    """Delete shards (and their markers) numbered `keep` or above: left by an earlier run with more shards."""
    from premover_data import layout

    for stale in sorted(out.glob(layout.SHARD.replace("{shard:05d}", "*"))):
        shard = int(stale.stem.split("-")[1])
        if shard >= keep:
            stale.unlink()
            layout.done_path(out, shard).unlink(missing_ok=True)


def run_shards(fn, jobs: list, out: Path, *, executor: str = "local", workers: int = 1, desc: str = "",
               unit: str = "shard", size=lambda job: 1, done_size=lambda result: 1,
               num_gpus: float = 0.0) -> tuple[list[dict], float, int]:
    """Run every shard job through one executor with a progress bar; returns the results in shard order, the
    seconds taken and the units done this run (not skipped)."""
    import time

    from tqdm import tqdm

    from premover_data.executors import run

    remove_leftovers(out)
    remove_stale_shards(out, len(jobs))
    started = time.perf_counter()
    results, fresh = [], 0
    with tqdm(total=sum(size(j) for j in jobs), desc=desc, unit=unit) as bar:
        for result in run(fn, jobs, executor, workers, num_gpus=num_gpus):
            results.append(result)
            if not result["skipped"]:
                fresh += done_size(result)
            bar.update(done_size(result))
            bar.set_postfix_str(f"{fresh / max(time.perf_counter() - started, 1e-9):.1f} {unit}s/s")
    results.sort(key=lambda r: r["shard"])
    return results, time.perf_counter() - started, fresh


def shard_done(out: Path, shard: int, fingerprint: str) -> dict | None:
    """A Parquet shard's marker record, if the shard is finished with this fingerprint."""
    from premover_data import layout

    return finished(layout.done_path(out, shard), fingerprint, out)


def write_parquet_shard(out: Path, shard: int, schema, table_rows: list[dict], fingerprint: str, config: dict,
                        inputs: dict[str, str], **record) -> dict:
    """Write a shard atomically, its file metadata carrying the parameters and the input checksums, then its
    marker; returns the marker's record."""
    import pyarrow.parquet as pq

    from premover_data import __version__, layout
    from premover_data.io import atomic_path, canonical_json

    metadata = {"premover.config": canonical_json(config), "premover.inputs": canonical_json(inputs),
                "premover.version": __version__}
    target = layout.shard_path(out, shard)
    with atomic_path(target) as tmp:
        pq.write_table(schema.table(table_rows, metadata), tmp, compression="zstd")
    return mark_finished(layout.done_path(out, shard), fingerprint, out, [target], shard=shard, **record)
