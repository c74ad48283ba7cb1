"""Where each stage's files go, as templates; a stage declares the ones it writes (`Stage.templates`), and they are
copied into its output's meta/info.json so readers never guess."""

from __future__ import annotations

from pathlib import Path

SHARD = "data/shard-{shard:05d}.parquet"
INFO = "meta/info.json"
REPORT = "meta/report.json"
RUN = "meta/run.json"  # this run's own facts (shards skipped, seconds, rates): not a function of the inputs, so
# .dvcignore keeps it out of the folder hashes that dvc.lock records
DONE = "meta/done/shard-{shard:05d}.json"
TENSORS = "data/shard-{shard:05d}.safetensors"  # cache-hidden: the hidden states
INDEX = "index/shard-{shard:05d}.parquet"  # cache-hidden: one row per (frame, prefix) pointing into TENSORS
VIDEO = "videos/shard-{shard:05d}.mp4"  # rollout: the filmed episode of the same shard's Parquet row
BACKBONE_MARKER = "premover_backbone.json"  # the backbone command's tiny random-init checkpoint: its sizes, seed


def shard_path(out: Path, shard: int) -> Path:
    return out / SHARD.format(shard=shard)


def done_path(out: Path, shard: int) -> Path:
    return out / DONE.format(shard=shard)


def tensors_path(out: Path, shard: int) -> Path:
    return out / TENSORS.format(shard=shard)


def index_path(out: Path, shard: int) -> Path:
    return out / INDEX.format(shard=shard)
