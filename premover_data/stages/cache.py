"""`cache-hidden`: the frozen backbone's layer-k hidden states of every (frame, prefix) pair, sharded.

One cache shard per prefixes shard (itself one per frames shard), so a shard's frames and prefixes are read
together. Per group of frames: each frame's SigLIP embeddings once, then one language-model forward per batch of
its (frame, prefix) pairs, padded to the batch's longest prompt. Stored per shard as safetensors (memory-mappable:
`safe_open(...).get_slice` reads one pair without loading the shard):

- `image`: (pairs, image tokens, d), the image-patch hidden states of each pair (they depend on the prefix text);
- `lang`: (sum of prefix token counts, d), the hidden states of each prefix's own tokens, packed;

and a Parquet index (`HIDDEN_INDEX`) pointing each (frame_key, prefix_id) at its rows.
"""

from __future__ import annotations

import io
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from premover_data import __version__, layout
from premover_data.io import atomic_path, canonical_json, config_hash, sha256_file
from premover_data.schema import HIDDEN_INDEX, VIEWS
from premover_data.stages.base import mark_finished, shard_done

STATE_KEY = "observation.state"


@dataclass(frozen=True)
class CacheConfig:
    checkpoint: str  # local checkpoint directory or hub id
    layer: int = 12
    prompt_format: str = "openpi"  # openpi (text only) | lerobot (text and the 256-bin state)
    batch_size: int = 16  # (frame, prefix) pairs per forward
    device: str = "auto"  # auto: cuda when available
    dtype: str = "auto"  # auto: bfloat16 on GPU, float32 on CPU
    attention: str = "eager"  # eager (as LeRobot's pi05 at inference) | sdpa (faster, equal to float tolerance)


@dataclass(frozen=True)
class CacheShardJob:
    shard: int
    frames_file: Path
    prefixes_file: Path
    inputs: tuple[str, str]  # sha256 of the two files
    backbone: str  # sha256 of the checkpoint's weights
    config: CacheConfig
    out: Path
    pairs: int

    @property
    def fingerprint(self) -> str:
        return config_hash({"config": asdict(self.config), "inputs": self.inputs, "backbone": self.backbone,
                            "schema": HIDDEN_INDEX.version, "version": __version__})


def backbone_checksum(checkpoint: str) -> str:
    weights = Path(checkpoint) / "model.safetensors"
    return sha256_file(weights) if weights.is_file() else f"hub:{checkpoint}"


def resolve_device(config: CacheConfig):
    import torch

    device = config.device if config.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
    if config.dtype == "auto":
        dtype = torch.bfloat16 if device.startswith("cuda") else torch.float32
    else:
        dtype = getattr(torch, config.dtype)
    return device, dtype


def state_normalizer(checkpoint: str):
    """The checkpoint's own state normalization (LeRobot saves its normalizer's statistics beside the weights),
    mapping a raw state into the [-1, 1] that LeRobot's pi05 prompt discretises."""
    from safetensors.numpy import load_file

    for path in sorted(Path(checkpoint).glob("policy_preprocessor*normalizer*.safetensors")):
        stats = load_file(str(path))
        if f"{STATE_KEY}.q01" in stats:
            lo, hi = stats[f"{STATE_KEY}.q01"], stats[f"{STATE_KEY}.q99"]
            return lambda s: 2.0 * (s - lo) / np.maximum(hi - lo, 1e-8) - 1.0
        if f"{STATE_KEY}.mean" in stats:
            mean, std = stats[f"{STATE_KEY}.mean"], stats[f"{STATE_KEY}.std"]
            return lambda s: (s - mean) / np.maximum(std, 1e-8)
    raise FileNotFoundError(f"{checkpoint}: no state normalizer statistics (policy_preprocessor*normalizer*."
                            f"safetensors) for the lerobot prompt format; use --prompt-format openpi")


def plan(frames_dir: Path, prefixes_dir: Path, config: CacheConfig, out: Path) -> list[CacheShardJob]:
    import pyarrow.parquet as pq

    frames = layout.shard_files(frames_dir)
    prefixes = layout.shard_files(prefixes_dir)
    if len(frames) != len(prefixes):
        raise ValueError(f"{len(frames)} frames shards but {len(prefixes)} prefixes shards: re-run prefixes")
    backbone = backbone_checksum(config.checkpoint)
    return [CacheShardJob(i, f, p, (sha256_file(f), sha256_file(p)), backbone, config, out,
                          pq.read_metadata(p).num_rows) for i, (f, p) in enumerate(zip(frames, prefixes))]


def projected_bytes(jobs: list[CacheShardJob], image_tokens: int, width: int, itemsize: int,
                    mean_prefix_tokens: float) -> int:
    return int(sum(j.pairs for j in jobs) * (image_tokens + mean_prefix_tokens) * width * itemsize)


_ENCODER: dict = {}


def encoder_for(config: CacheConfig):
    """The worker's backbone, loaded once per process."""
    key = (config.checkpoint, config.layer, config.prompt_format, config.device, config.dtype, config.attention)
    if _ENCODER.get("key") != key:
        from premover_data.backbones.pi05 import Pi05Prefix, load_policy
        from premover_data.backbones.tokenizer import load_tokenizer

        device, dtype = resolve_device(config)
        policy = load_policy(config.checkpoint, device=device, dtype=dtype)
        local = Path(config.checkpoint) if Path(config.checkpoint).is_dir() else None
        _ENCODER.update(key=key, encoder=Pi05Prefix(policy, load_tokenizer(local), config.layer,
                                                    config.prompt_format, config.attention),
                        normalize=state_normalizer(config.checkpoint) if config.prompt_format == "lerobot" else None)
    return _ENCODER["encoder"], _ENCODER["normalize"]


def decode_png(blob: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(blob)).convert("RGB"))


def encode_pairs(encoder, normalize, frames: list[dict], pairs: list[dict], batch_size: int):
    """Yield (pair, image hidden (N_img, d), prefix-token hidden (L, d), token span) for every pair, frames in
    groups whose pairs fill about one batch, SigLIP once per frame."""
    import torch

    by_frame = defaultdict(list)
    for pair in pairs:
        by_frame[pair["frame_key"]].append(pair)
    per_frame = max(1, batch_size // max(1, max(len(v) for v in by_frame.values())))
    image_tokens = None
    for start in range(0, len(frames), per_frame):
        group = frames[start:start + per_frame]
        views = [np.stack([decode_png(f[f"{view}_image"]) for f in group]) for view in VIEWS]
        embs, masks = encoder.embed_images(views)
        image_tokens = len(VIEWS) * (embs.shape[1] // len(encoder.image_keys))
        batch = [(i, p) for i, f in enumerate(group) for p in by_frame[f["frame_key"]]]
        for b in range(0, len(batch), batch_size):
            chunk = batch[b:b + batch_size]
            rows = torch.tensor([i for i, _ in chunk], device=embs.device)
            states = [normalize(np.asarray(group[i]["state"], dtype=np.float64)) if normalize else None
                      for i, _ in chunk]
            tokens = encoder.tokenize([p["prefix"] for _, p in chunk], states)
            hidden = encoder.hidden(embs[rows], masks[rows], tokens)
            n_img = embs.shape[1]
            for j, (_, pair) in enumerate(chunk):
                a, e = tokens.spans[j]
                yield pair, hidden[j, :image_tokens], hidden[j, n_img + a:n_img + e], (a, e)


def run_shard(job: CacheShardJob) -> dict:
    import pyarrow.parquet as pq
    import torch
    from safetensors.torch import save_file

    done = shard_done(job.out, job.shard, job.fingerprint)
    if done is not None:
        return {**done, "skipped": True}
    encoder, normalize = encoder_for(job.config)
    frames = pq.read_table(job.frames_file, columns=["frame_key", "split", "state",
                                                     *[f"{v}_image" for v in VIEWS]]).to_pylist()
    pairs = pq.read_table(job.prefixes_file, columns=["frame_key", "prefix_id", "prefix", "label"]).to_pylist()
    split_of = {f["frame_key"]: f["split"] for f in frames}
    images, langs, index, offset = [], [], [], 0
    for pair, h_img, h_lang, (a, e) in encode_pairs(encoder, normalize, frames, pairs, job.config.batch_size):
        index.append({"frame_key": pair["frame_key"], "prefix_id": pair["prefix_id"],
                      "split": split_of[pair["frame_key"]], "label": pair["label"], "shard": job.shard,
                      "row": len(images), "lang_offset": offset, "lang_len": e - a, "token_start": a,
                      "token_end": e, "layer": job.config.layer, "backbone": job.backbone,
                      "prompt_format": job.config.prompt_format})
        images.append(h_img.cpu())
        langs.append(h_lang.cpu())
        offset += e - a
    width = encoder.width
    tensors = {"image": torch.stack(images).contiguous() if images else torch.zeros((0, 0, width)),
               "lang": torch.cat(langs).contiguous() if langs else torch.zeros((0, width))}
    tensors_file, index_file = layout.tensors_path(job.out, job.shard), layout.index_path(job.out, job.shard)
    provenance = canonical_json({"config": asdict(job.config), "backbone": job.backbone, "version": __version__,
                                 "inputs": {str(job.frames_file): job.inputs[0], str(job.prefixes_file): job.inputs[1]}})
    with atomic_path(tensors_file) as tmp:
        # one metadata key: safetensors writes its metadata map in a per-process random order
        save_file(tensors, str(tmp), metadata={"premover": provenance})
    with atomic_path(index_file) as tmp:
        pq.write_table(HIDDEN_INDEX.table(index, {"premover.provenance": provenance}), tmp, compression="zstd")
    record = mark_finished(layout.done_path(job.out, job.shard), job.fingerprint, job.out,
                           [tensors_file, index_file], shard=job.shard, rows=len(index), lang_tokens=offset,
                           bytes=tensors_file.stat().st_size, width=width,
                           image_tokens=int(tensors["image"].shape[1]) if images else 0)
    return {**record, "skipped": False}


def read_pair(out: Path, row: dict):
    """(image hidden, prefix-token hidden) of one index row, read through a memory map."""
    from safetensors import safe_open

    with safe_open(str(layout.tensors_path(out, row["shard"])), framework="pt") as f:
        image = f.get_slice("image")[row["row"]]
        lang = f.get_slice("lang")[row["lang_offset"]:row["lang_offset"] + row["lang_len"]]
    return image, lang
