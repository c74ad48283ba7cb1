"""The prefixes stage's output: four word-level prefixes per frame with readiness labels (schema PREFIXES; recipe
v2: PREFIXES_V2, eight a frame, with what each identifies)."""

from __future__ import annotations

from premover_data.artifacts.base import RowShards
from premover_data.schema import PREFIXES, PREFIXES_V2

STAGE = "prefixes"


class Prefixes(RowShards):
    """A prefixes output folder, opened and checked."""

    stage = STAGE
    schema = PREFIXES
    variants = (PREFIXES_V2,)

    def rows_per_shard(self) -> list[int]:
        return [s.rows for s in self.info.shards]
