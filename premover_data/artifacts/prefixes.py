"""The prefixes stage's output: four word-level prefixes per frame with readiness labels (schema PREFIXES)."""

from __future__ import annotations

from premover_data.artifacts.base import RowShards
from premover_data.schema import PREFIXES

STAGE = "prefixes"


class Prefixes(RowShards):
    """A prefixes output folder, opened and checked."""

    stage = STAGE
    schema = PREFIXES

    def rows_per_shard(self) -> list[int]:
        return [s.rows for s in self.info.shards]
