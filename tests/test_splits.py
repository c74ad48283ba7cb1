"""--splits: only the data each split needs, in replay and cache-hidden, with the projection printed first."""

import pyarrow.dataset as ds
import pytest

from premover_data.errors import ConfigError
from premover_data.manifest import Manifest, ManifestFile, parse_splits, select
from tests.factories import copy_file, fast_replay_config


def test_parse_and_select_keep_each_tasks_first_n_by_demo_index():
    assert parse_splits(["train", "evaluation:3"]) == {"train": None, "evaluation": 3}
    assert parse_splits([]) == {}
    for bad in ("eval", "evaluation:0", "evaluation:x"):
        with pytest.raises(ConfigError, match="expected one of train, calibration, evaluation, optionally with :N"):
            parse_splits([bad])
    items = [(task, split, i) for task in ("a", "b") for i, split in
             [(20, "evaluation"), (3, "train"), (16, "evaluation"), (11, "calibration"), (15, "evaluation")]]
    kept = select(items, parse_splits(["train", "evaluation:2"]), key=lambda x: x)
    assert kept == [(t, s, i) for t in ("a", "b") for s, i in [("train", 3), ("evaluation", 16),
                                                               ("evaluation", 15)]]
    assert select(items, {}, key=lambda x: x) == items


def test_replay_and_cache_keep_only_the_selected_splits(demo_file, backbone_dir, tmp_path, capsys):
    """demo_0 is train, demo_1 evaluation (the manifest's rule): replay --splits train makes demo_0's frames alone
    and says so first; cache-hidden --splits evaluation:1 over both caches demo_1's pairs alone."""
    from dataclasses import replace

    from premover_data import api
    from premover_data.stages.cache_hidden import CacheConfig
    from premover_data.stages.prefixes import PrefixesConfig

    copy_file(demo_file, tmp_path / "files" / demo_file.name)
    Manifest("t", "libero", "files", {"train": (0, 0), "evaluation": (1, 1)}, (ManifestFile(demo_file.name),),
             tmp_path / "m.yaml").save()
    api.replay(tmp_path / "train", replace(fast_replay_config(), splits=("train",)),
                            manifest=tmp_path / "m.yaml")
    frames = ds.dataset(tmp_path / "train" / "data", format="parquet").to_table(columns=["episode", "split"])
    assert set(frames["split"].to_pylist()) == {"train"} and len(set(frames["episode"].to_pylist())) == 1
    assert f"1 demos of 2 (--splits train): {frames.num_rows} frames, {4 * frames.num_rows} (frame, prefix) pairs" \
        in capsys.readouterr().err

    both = tmp_path / "both"
    api.replay(both, fast_replay_config(), manifest=tmp_path / "m.yaml")
    api.prefixes(both, tmp_path / "prefixes", PrefixesConfig())
    api.cache_hidden(both, tmp_path / "prefixes", tmp_path / "hidden",
                     CacheConfig(checkpoint=str(backbone_dir), batch_size=8, splits=("evaluation:1",)))
    index = ds.dataset(tmp_path / "hidden" / "index", format="parquet").to_table(columns=["split", "frame_key"])
    prefixes = ds.dataset(tmp_path / "prefixes" / "data", format="parquet").to_table(columns=["split"])
    assert set(index["split"].to_pylist()) == {"evaluation"}
    assert index.num_rows == prefixes["split"].to_pylist().count("evaluation") > 0
