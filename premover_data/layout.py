"""Where each stage's files go, as templates; copied into each output's meta/info.json so readers never guess."""

from __future__ import annotations

from pathlib import Path

SHARD = "data/shard-{shard:05d}.parquet"
INFO = "meta/info.json"
REPORT = "meta/report.json"
DONE = "meta/done/shard-{shard:05d}.json"


def shard_path(out: Path, shard: int) -> Path:
    return out / SHARD.format(shard=shard)


def done_path(out: Path, shard: int) -> Path:
    return out / DONE.format(shard=shard)


def templates() -> dict[str, str]:
    return {"shard": SHARD, "info": INFO, "report": REPORT, "done": DONE}
