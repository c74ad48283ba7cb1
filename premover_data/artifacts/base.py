"""meta/info.json as one dataclass, and the checks every reader makes when it opens a stage's folder."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from premover_data import __version__, paths
from premover_data.errors import ArtifactError
from premover_data.io import config_hash, write_json_atomic
from premover_data.numerics import record as numeric_record
from premover_data.parameters import recorded
from premover_data.recipes import Recipe


@dataclass(frozen=True)
class ShardEntry:
    shard: int
    fingerprint: str
    rows: int
    files: dict[str, int]  # relative path -> bytes


@dataclass(frozen=True)
class StageInfo:
    """What a finished run wrote: meta/info.json, field for field."""

    stage: str
    version: str
    schema: dict[str, Any] | None  # {name, version, columns}
    templates: dict[str, str]
    config: dict[str, Any]
    inputs: dict[str, str]  # path -> sha256 of every file the run read
    shards: list[ShardEntry]
    rows: int
    fingerprint: str  # of the shard fingerprints together: the folder's identity
    details: dict[str, Any] = field(default_factory=dict)  # the stage's own facts (split rule, backbone, width)
    numerics: dict[str, Any] = field(default_factory=dict)  # the numeric floor and the versions that computed it

    @classmethod
    def for_run(cls, stage, results, inputs: dict[str, str], details: dict) -> "StageInfo":
        schema = stage.schema
        shards = [ShardEntry(r.shard, r.fingerprint, r.rows, r.files) for r in results]
        return cls(stage.name, __version__,
                   {"name": schema.name, "version": schema.version, "columns": list(schema.names)} if schema else None,
                   {**stage.templates, "info": paths.INFO, "report": paths.REPORT, "done": paths.DONE},
                   recorded(stage.config), dict(sorted(inputs.items())), shards, sum(r.rows for r in results),
                   config_hash([s.fingerprint for s in shards]), details, numeric_record())

    def write(self, folder: Path) -> None:
        write_json_atomic(Path(folder) / paths.INFO, asdict(self))

    @classmethod
    def read(cls, folder: Path) -> "StageInfo":
        path = Path(folder) / paths.INFO
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
            doc["shards"] = [ShardEntry(**s) for s in doc["shards"]]
            return cls(**doc)
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
            raise ArtifactError(f"{path}: not a meta/info.json this version reads ({exc.__class__.__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''}); re-run the stage") from None


class RowShards:
    """A stage folder of Parquet row shards (`data/shard-NNNNN.parquet`), opened and checked; subclasses name the
    stage and the schema."""

    stage: str
    schema = None
    variants: tuple = ()  # the schemas a recipe writes instead (recipes.py), told apart by name

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.schema = self.written_schema()
        self.info = open_folder(self.folder, self.stage, self.schema)
        self.files = [paths.shard_path(self.folder, s.shard) for s in self.info.shards]

    def written_schema(self):
        """The schema the folder's meta/info.json names, of this reader's; its default otherwise (a folder that
        is not a finished output is refused by open_folder)."""
        try:
            name = json.loads((self.folder / paths.INFO).read_text(encoding="utf-8"))["schema"]["name"]
        except (OSError, ValueError, KeyError, TypeError):
            name = None
        return next((s for s in self.variants if s.name == name), type(self).schema)

    @property
    def recipe(self) -> Recipe:
        """The recipe the folder was made with (a v1 output records none: parameters.param(added=True))."""
        return Recipe(self.info.config.get("recipe", Recipe.v1))

    def nonempty(self, needed_by: str) -> "RowShards":
        """Itself, or one line when it holds no row: a stage that needs rows never runs on none."""
        if not self.info.rows:
            raise ArtifactError(f"{self.folder}: 0 rows ({self.stage} made none: its meta/report.json says why), "
                                f"so nothing for {needed_by}")
        return self

    def table(self, columns: list[str] | None = None, filter=None):
        import pyarrow.dataset as ds

        return ds.dataset([str(f) for f in self.files], schema=self.schema.arrow(), format="parquet").to_table(
            columns=columns, filter=filter)

    def read_shard(self, index: int, columns: list[str] | None = None) -> list[dict]:
        import pyarrow.parquet as pq

        return pq.read_table(self.files[index], columns=columns).to_pylist()


def check_file(path: Path, fingerprint: str, schema=None) -> None:
    """An output file's own metadata carries `fingerprint` (Parquet schema metadata; safetensors header), and a
    Parquet file matches the stage's schema (every stage folder's Parquet files hold its rows or its index)."""
    try:
        if path.suffix == ".parquet":
            import pyarrow.parquet as pq

            arrow = pq.read_schema(path)
            carried = (arrow.metadata or {}).get(b"premover.fingerprint", b"").decode()
        elif path.suffix == ".safetensors":
            from safetensors import safe_open

            with safe_open(str(path), framework="np") as f:
                carried = json.loads((f.metadata() or {}).get("premover", "{}")).get("fingerprint")
        else:
            return
    except Exception as exc:  # pyarrow and safetensors raise their own types for a damaged file
        raise ArtifactError(f"{path}: cannot be read ({exc.__class__.__name__}: {str(exc).splitlines()[0]}): "
                            f"truncated or damaged; re-run the stage") from None
    if path.suffix == ".parquet" and schema is not None:
        schema.validate(arrow, where=path)
    if carried != fingerprint:
        raise ArtifactError(f"{path}: written by another run than {paths.INFO} records (a re-run that did not "
                            f"finish?): re-run the stage")


def open_folder(folder: Path, stage: str, schema=None) -> StageInfo:
    """The folder's StageInfo, after checking it is a finished `stage` output of this schema version whose every
    shard is present, carries its recorded fingerprint, and is the only one of its number."""
    folder = Path(folder)
    if not folder.exists():
        raise ArtifactError(f"{folder}: no such folder; run `premover-data {stage}` to make it")
    if not folder.is_dir():
        raise ArtifactError(f"{folder}: a file, not a {stage} output folder")
    if not (folder / paths.INFO).is_file():
        raise ArtifactError(f"{folder}: no {paths.INFO}, so not a finished {stage} output (an empty folder, "
                            f"another kind of folder, or a run that did not finish): run `premover-data {stage}`")
    info = StageInfo.read(folder)
    if info.stage != stage:
        raise ArtifactError(f"{folder}: a {info.stage} output, expected a {stage} output")
    if schema is not None and (info.schema or {}).get("version") != schema.version:
        raise ArtifactError(f"{folder}: {schema.name} schema version {(info.schema or {}).get('version')}, this "
                            f"version of premover-data reads {schema.version}: re-run `premover-data {stage}`")
    listed = set()
    for entry in info.shards:
        for rel in entry.files:
            path = folder / rel
            listed.add(rel)
            if not path.is_file():
                raise ArtifactError(f"{path}: listed in {paths.INFO} but missing: re-run `premover-data {stage}`")
            check_file(path, entry.fingerprint, schema)
    for template in info.templates.values():
        if "{shard" in template and template != info.templates.get("done"):
            prefix, suffix = template.split("{shard:05d}")
            extra = sorted(str(p.relative_to(folder)) for p in folder.glob(prefix + "*" + suffix))
            extra = [rel for rel in extra if rel not in listed]
            if extra:
                raise ArtifactError(f"{folder / extra[0]}: a shard {paths.INFO} does not list (a stale run's): "
                                    f"re-run `premover-data {stage}`")
    return info
