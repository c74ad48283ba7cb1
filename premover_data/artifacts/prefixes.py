"""The prefixes stage's output: four word-level prefixes per frame with readiness labels (schema PREFIXES)."""

from __future__ import annotations

from pathlib import Path

from premover_data import layout
from premover_data.artifacts.base import open_folder
from premover_data.schema import PREFIXES

STAGE = "prefixes"


class Prefixes:
    """A prefixes output folder, opened and checked."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.info = open_folder(self.folder, STAGE, PREFIXES)
        self.files = [layout.shard_path(self.folder, s.shard) for s in self.info.shards]

    def table(self, columns: list[str] | None = None):
        import pyarrow.dataset as ds

        return ds.dataset([str(f) for f in self.files], schema=PREFIXES.arrow(), format="parquet").to_table(
            columns=columns)

    def read_shard(self, index: int, columns: list[str] | None = None) -> list[dict]:
        import pyarrow.parquet as pq

        return pq.read_table(self.files[index], columns=columns).to_pylist()

    def rows_per_shard(self) -> list[int]:
        return [s.rows for s in self.info.shards]
