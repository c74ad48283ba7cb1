import json
import signal
import subprocess
import sys
import time

import pyarrow.dataset as ds
import pytest
import torch

pytest.importorskip("lerobot")

from premover_data import api, paths  # noqa: E402
from premover_data.io import sha256_file  # noqa: E402
from premover_data.schema import HIDDEN_INDEX  # noqa: E402
from premover_data.artifacts.hidden import HiddenCache  # noqa: E402
from premover_data.stages.cache_hidden import CacheConfig, Encoder  # noqa: E402


def test_index_covers_every_pair(cached, prefixes_dir):
    result, out, _ = cached
    index = ds.dataset(out / "index", format="parquet").to_table()
    HIDDEN_INDEX.validate(index.schema)
    prefixes = ds.dataset(prefixes_dir / "data", format="parquet").to_table(columns=["frame_key", "prefix_id",
                                                                                     "label"])
    assert sorted(zip(index["frame_key"].to_pylist(), index["prefix_id"].to_pylist())) == \
        sorted(zip(prefixes["frame_key"].to_pylist(), prefixes["prefix_id"].to_pylist()))
    assert result.rows == index.num_rows
    assert set(index["layer"].to_pylist()) == {12} and set(index["prompt_format"].to_pylist()) == {"openpi"}
    info = json.loads((out / paths.INFO).read_text())
    assert info["details"]["backbone"] == index["backbone"][0].as_py() and info["details"]["width"] == 64
    assert info["templates"]["tensors"] == paths.TENSORS


def test_cache_round_trip_is_bit_exact(cached, replayed, prefixes_dir):
    """What a shard stores, read back through the memory map, equals the computation that wrote it, bit for bit;
    a pair computed alone agrees to float tolerance (batching only pads)."""
    import pyarrow.parquet as pq

    from premover_data.stages import cache_hidden as stage

    _, out, config = cached
    frames = pq.read_table(paths.shard_path(replayed[1], 0)).to_pylist()
    pairs = pq.read_table(paths.shard_path(prefixes_dir, 0)).to_pylist()
    encoder = Encoder(config).get()
    cache = HiddenCache(out)
    computed = {(p["frame_key"], p["prefix_id"]): (img, lang, span) for p, img, lang, span in
                stage.encode_pairs(encoder, frames, pairs, config.batch_size)}
    index = pq.read_table(paths.index_path(out, 0)).to_pylist()
    assert len(index) == len(computed) == len(pairs)
    for row in index:
        image, lang = cache.pair(row)
        img, lng, span = computed[(row["frame_key"], row["prefix_id"])]
        assert span == (row["token_start"], row["token_end"]) and lang.shape == (row["lang_len"], 64)
        assert image.shape == (512, 64)
        assert torch.equal(image, img.cpu()) and torch.equal(lang, lng.cpu())
    row = index[5]
    pair = next(p for p in pairs if (p["frame_key"], p["prefix_id"]) == (row["frame_key"], row["prefix_id"]))
    frame = next(f for f in frames if f["frame_key"] == row["frame_key"])
    (_, alone_img, alone_lang, _), = stage.encode_pairs(encoder, [frame], [pair], batch_size=1)
    image, lang = cache.pair(row)
    torch.testing.assert_close(image, alone_img.cpu(), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(lang, alone_lang.cpu(), rtol=1e-4, atol=1e-4)


def test_disk_check_refuses_with_numbers(replayed, prefixes_dir, backbone_dir, tmp_path, monkeypatch):
    import shutil

    from premover_data.errors import PremoverError

    monkeypatch.setattr(shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(10**9, 10**9 - 1000, 1000))
    with pytest.raises(PremoverError, match=r"the cache needs 0\.\d+ GiB but only 0\.00 GiB is free"):
        api.cache_hidden(replayed[1], prefixes_dir, tmp_path, CacheConfig(checkpoint=str(backbone_dir)))
    assert not list((tmp_path).glob("data/*"))


def test_resume_after_kill(cached, replayed, prefixes_dir, backbone_dir, tmp_path):
    _, out, _ = cached
    args = [sys.executable, "-m", "premover_data.cli.app", "cache-hidden", str(replayed[1]), str(prefixes_dir),
            "--checkpoint", str(backbone_dir), "--batch-size", "8", "--out", str(tmp_path)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 300
    while not paths.done_path(tmp_path, 0).exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert paths.done_path(tmp_path, 0).exists()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "(1 already done)" in again.stdout
    assert list(tmp_path.rglob("*.tmp")) == []
    for shard in (0, 1):
        assert sha256_file(paths.tensors_path(tmp_path, shard)) == sha256_file(paths.tensors_path(out, shard))
