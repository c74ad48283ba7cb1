"""One digest per part of a stage's output, so two machines' outputs can be compared part by part without moving
the files (meta/report.json's `parts`; tests/test_default_lock.py names the first part that differs).

A part is what a reader would call one kind of data: a Parquet column (`agentview_mask`, `success`), a safetensors
tensor (`image`, `lang.12`), an HDF5 dataset or attribute with the demo number folded away (`states`,
`obs/agentview_rgb`, `attrs/init_state`), or any other file whole, by its name with the shard number folded away
(`videos/shard-*.mp4`, `metrics.json`). Each job's file digests go into its completion marker (`file_parts`,
computed as the job writes them); the stage's digest of a part hashes its shards' in shard order (`combine`).
"""

from __future__ import annotations

import hashlib
import json
import pickle
import re
import struct
from pathlib import Path

SHARD_NUMBER = re.compile(r"\d{5}")
DEMO = re.compile(r"^data/demo_\d+/?")


def _digest(h) -> str:
    return h.hexdigest()[:16]


def parquet_parts(path: Path) -> dict[str, str]:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    return {name: _digest(hashlib.sha256(pickle.dumps(table.column(name).to_pylist(), protocol=5)))
            for name in table.column_names}


def safetensors_parts(path: Path) -> dict[str, str]:
    """Each tensor's raw bytes with its dtype and shape (read without a framework: bfloat16 included)."""
    with open(path, "rb") as f:
        (size,) = struct.unpack("<Q", f.read(8))
        header = json.loads(f.read(size))
        data = f.read()
    out = {}
    for name, entry in sorted(header.items()):
        if name == "__metadata__":
            continue
        begin, end = entry["data_offsets"]
        h = hashlib.sha256(f"{entry['dtype']}{entry['shape']}".encode())
        h.update(data[begin:end])
        out[name] = _digest(h)
    return out


def hdf5_parts(path: Path) -> dict[str, str]:
    """Every dataset and attribute, the demos' folded together in the file's order (`demo_0`, `demo_1`, ...)."""
    import h5py
    import numpy as np

    hashes: dict[str, hashlib._Hash] = {}

    def add(part: str, value) -> None:
        value = np.asarray(value)
        h = hashes.setdefault(part, hashlib.sha256())
        h.update(f"{value.dtype.str}{value.shape}".encode())
        h.update(value.tobytes() if value.dtype != object else pickle.dumps(value.tolist(), protocol=5))

    def natural(name: str):
        return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]

    def walk(group, prefix: str) -> None:
        for key in sorted(group.attrs, key=natural):
            add(DEMO.sub("", f"{prefix}attrs/{key}"), group.attrs[key])
        for key in sorted(group, key=natural):
            item = group[key]
            if isinstance(item, h5py.Group):
                walk(item, f"{prefix}{key}/")
            else:
                add(DEMO.sub("", f"{prefix}{key}"), item[()])

    with h5py.File(path, "r") as f:
        walk(f, "")
    return {part: _digest(h) for part, h in hashes.items()}


READERS = {".parquet": parquet_parts, ".safetensors": safetensors_parts, ".hdf5": hdf5_parts}


def file_parts(root: Path, files: list[Path]) -> dict[str, str]:
    """The parts of one job's output files: {part: digest}. A file of another kind is one part, named by its path
    under `root` with the shard number folded (`videos/shard-*.mp4`)."""
    out: dict[str, str] = {}
    for path in files:
        relative, reader = Path(path).relative_to(root), READERS.get(path.suffix)
        if reader is None:
            found = {SHARD_NUMBER.sub("*", relative.as_posix()): _digest(hashlib.sha256(path.read_bytes()))}
        else:  # a second kind of table (cache-hidden's index/) keeps its folder's name
            folder = relative.parts[0] if len(relative.parts) > 1 and relative.parts[0] in ("index",) else ""
            found = {f"{folder}/{part}" if folder else part: digest for part, digest in reader(path).items()}
        for key, digest in found.items():  # one job's files sharing a part (a demos task file's suites): chained
            out[key] = _digest(hashlib.sha256(f"{out[key]}{digest}".encode())) if key in out else digest
    return out


def combine(per_shard: list[dict[str, str]]) -> dict[str, str]:
    """The stage's digest of each part: its shards' digests in shard order (a shard without the part adds nothing)."""
    hashes: dict[str, hashlib._Hash] = {}
    for number, parts in enumerate(per_shard):
        for part, digest in sorted(parts.items()):
            hashes.setdefault(part, hashlib.sha256()).update(f"{number}:{digest};".encode())
    return {part: _digest(h) for part, h in sorted(hashes.items())}


def folder_parts(folder: Path) -> dict[str, str]:
    """A stage output's parts: its meta/report.json's, or, for a folder without one (the backbone command's
    checkpoint), every file's, over the files in name order."""
    folder = Path(folder)
    report = folder / "meta" / "report.json"
    if report.is_file():
        return json.loads(report.read_text())["parts"]
    return file_parts(folder, sorted(p for p in folder.rglob("*") if p.is_file() and p.name != "run.json"))


def machine() -> dict:
    """The CPU a lock or a run was made on, as the lock test names it."""
    from premover_data.numerics import cpu_flags, observed

    flags = cpu_flags()
    return {"cpu": observed()["cpu"], "avx2": "avx2" in flags, "fma": "fma" in flags,
            "avx512": sorted(f for f in flags if f.startswith("avx512"))}
