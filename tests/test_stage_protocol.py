"""The stage protocol's contracts, on the real stages: skip-if-done, stale clean-up through each stage's own
templates, and readers that refuse unfinished, stale, foreign or mixed folders in one line."""

import json
import shutil
from pathlib import Path

import pytest
import yaml

from premover_data import api, paths
from premover_data.errors import ArtifactError
from premover_data.schema import PREFIXES
from premover_data.stages.base import remove_stale_shards
from premover_data.stages.prefixes import PrefixesConfig

ROOT = Path(__file__).parent.parent


def test_stale_shards_of_every_template_are_removed(tmp_path):
    """After a re-shard from 3 shards to 1, the cache's old tensors, index files and markers all go."""
    from premover_data.stages.cache_hidden import CacheStage

    for shard in range(3):
        for template in (*CacheStage.templates.values(), paths.DONE):
            path = tmp_path / template.format(shard=shard)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("x")
    (tmp_path / "index" / "notes.txt").write_text("kept")
    remove_stale_shards(tmp_path, [*CacheStage.templates.values(), paths.DONE], {0})
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()) == [
        "data/shard-00000.safetensors", "index/notes.txt", "index/shard-00000.parquet", "meta/done/shard-00000.json"]


def test_rerun_skips_and_clears_a_stale_shard(replayed, tmp_path):
    out = tmp_path / "prefixes"
    first = api.prefixes(replayed[1], out, PrefixesConfig())
    report, run = (out / paths.REPORT).read_bytes(), json.loads((out / paths.RUN).read_text())
    shutil.copyfile(paths.shard_path(out, 0), paths.shard_path(out, 7))
    shutil.copyfile(paths.done_path(out, 0), paths.done_path(out, 7))
    again = api.prefixes(replayed[1], out, PrefixesConfig())
    assert (first.skipped, again.skipped, again.shards) == (0, 2, 2)
    assert not paths.shard_path(out, 7).exists() and not paths.done_path(out, 7).exists()
    info = json.loads((out / paths.INFO).read_text())
    assert [s["shard"] for s in info["shards"]] == [0, 1] and info["stage"] == "prefixes"
    # what happened is the same bytes; how this run went (skipped, seconds) is in meta/run.json, outside DVC's hashes
    assert (out / paths.REPORT).read_bytes() == report
    assert (run["skipped_shards"], json.loads((out / paths.RUN).read_text())["skipped_shards"]) == (0, 2)
    assert "**/meta/run.json" in (ROOT / ".dvcignore").read_text().split()


def test_the_progress_bar_counts_this_runs_work_at_tqdms_own_rate(replayed, tmp_path, capsys):
    """One rate, tqdm's, averaged over the run: skipped shards leave the bar's total instead of counting as done in
    no time (before, a rate of our own beside tqdm's read "0.0 tasks/s" for slow units)."""
    out = tmp_path / "prefixes"
    api.prefixes(replayed[1], out, PrefixesConfig())
    first = capsys.readouterr().err.replace("\r", "\n").splitlines()[-1]
    api.prefixes(replayed[1], out, PrefixesConfig())
    again = capsys.readouterr().err.replace("\r", "\n").splitlines()[-1]
    assert "shards/s" not in first + again and "shard/s]" in first
    assert " 2/2 " in first and "prefixes: 0shard [" in again  # nothing left to do: no total, no rate


@pytest.fixture
def prefixes_copy(prefixes_dir, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(prefixes_dir, copy)
    return copy


def refused(folder, match):
    from premover_data.artifacts.prefixes import Prefixes

    with pytest.raises(ArtifactError, match=match) as caught:
        Prefixes(folder)
    assert "\n" not in str(caught.value)


def test_reader_refuses_a_missing_or_unfinished_folder(prefixes_copy, tmp_path):
    refused(tmp_path / "nowhere", "no such folder; run `premover-data prefixes`")
    (prefixes_copy / paths.INFO).unlink()
    refused(prefixes_copy, "no meta/info.json, so not a finished prefixes output")


def test_reader_refuses_another_stage_and_another_schema_version(prefixes_copy, replayed):
    refused(replayed[1], "a replay output, expected a prefixes output")
    info = json.loads((prefixes_copy / paths.INFO).read_text())
    info["schema"]["version"] = 0
    (prefixes_copy / paths.INFO).write_text(json.dumps(info))
    refused(prefixes_copy, f"prefixes schema version 0, this version of premover-data reads {PREFIXES.version}")


def test_reader_refuses_a_shard_of_another_run_and_a_stale_shard(prefixes_copy, replayed, tmp_path):
    other = tmp_path / "other"
    api.prefixes(replayed[1], other, PrefixesConfig(seed=1))
    kept = paths.shard_path(prefixes_copy, 1).read_bytes()
    shutil.copyfile(paths.shard_path(other, 1), paths.shard_path(prefixes_copy, 1))
    refused(prefixes_copy, r"shard-00001.parquet: written by another run")
    paths.shard_path(prefixes_copy, 1).write_bytes(kept)
    shutil.copyfile(paths.shard_path(prefixes_copy, 0), paths.shard_path(prefixes_copy, 5))
    refused(prefixes_copy, r"shard-00005.parquet: a shard meta/info.json does not list")


def test_a_downstream_stage_refuses_an_unfinished_input(prefixes_copy, replayed, backbone_dir, tmp_path):
    from premover_data.stages.cache_hidden import CacheConfig

    (prefixes_copy / paths.INFO).unlink()
    with pytest.raises(ArtifactError, match="not a finished prefixes output"):
        api.cache_hidden(replayed[1], prefixes_copy, tmp_path / "h", CacheConfig(checkpoint=str(backbone_dir)))


def test_every_dvc_stage_depends_on_the_code_it_runs_through():
    shared = ["stages/base.py", "artifacts", "io.py", "paths.py", "errors.py", "executors"]  # no api.py, no cli/
    own = {"demos": ["stages/demos.py", "sim", "sources"], "replay": ["stages/replay.py", "sim", "schema.py"],
           "prefixes": ["stages/prefixes.py", "language", "schema.py"],
           "cache-hidden": ["stages/cache_hidden.py", "backbones", "schema.py"],
           "train-heads": ["stages/train_heads.py", "heads", "schema.py"],
           "evaluate": ["stages/evaluate.py", "heads", "schema.py"]}
    for dvc_file in (ROOT / "dvc.yaml", *sorted(ROOT.glob("pipelines/*/dvc.yaml"))):
        prefix = "" if dvc_file.parent == ROOT else "../../"
        for name, stage in yaml.safe_load(dvc_file.read_text())["stages"].items():
            if name in own:
                for module in [*shared, *own[name]]:
                    assert f"{prefix}premover_data/{module}" in stage["deps"], (dvc_file, name, module)
