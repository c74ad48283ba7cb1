"""The prefixes stage's output: four word-level prefixes per frame with readiness labels (schema PREFIXES; recipe
v2: PREFIXES_V2, eight a frame, with what each identifies; `_HEARD`: drawn from a recogniser's hypotheses)."""

from __future__ import annotations

from premover_data.artifacts.base import RowShards
from premover_data.schema import PREFIXES, PREFIXES_HEARD, PREFIXES_V2, PREFIXES_V2_HEARD

STAGE = "prefixes"


class Prefixes(RowShards):
    """A prefixes output folder, opened and checked."""

    stage = STAGE
    schema = PREFIXES
    variants = (PREFIXES_V2, PREFIXES_HEARD, PREFIXES_V2_HEARD)

    def rows_per_shard(self) -> list[int]:
        return [s.rows for s in self.info.shards]
