"""cache-hidden throughput against the raw backbone forward on the same batches, in one run.

    .venv/bin/python benchmarks/cache_bench.py [--frames data/frames --prefixes data/prefixes --checkpoint data/backbone]
    .venv/bin/python benchmarks/cache_bench.py --full-size   # on a GPU: full-size random-init pi05, bf16, layer 12

raw forward: for each batch of (frame, prefix) pairs, LeRobot's own `embed_prefix` (SigLIP for every pair) and the
language model run to the layer, inputs already decoded and tokenized, nothing stored. cache-hidden: the stage end
to end (PNG decoding, SigLIP once per frame, forward, safetensors and index writing). Target: cache >= 0.8x raw.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FLOP_PER_SAMPLE_FULL = 2.1e12  # DESIGN.md: ~2.1 TFLOP per (frame, prefix) at layer 12 with ~48 text tokens


def raw_forward_rate(encoder, frames, pairs, batch_size: int) -> float:
    import numpy as np
    import torch

    from premover_data.schema import VIEWS
    from premover_data.artifacts.frames import decode_image
    from lerobot.policies.common.vla_utils import make_att_2d_masks, prepare_attention_masks_4d

    by_key = {f["frame_key"]: f for f in frames}
    batches = []
    for b in range(0, len(pairs), batch_size):
        chunk = pairs[b:b + batch_size]
        images = [encoder.preprocess(np.stack([decode_image(by_key[p["frame_key"]][f"{v}_image"]) for p in chunk]))
                  for v in VIEWS]
        batches.append((images, encoder.tokenize([p["prefix"] for p in chunk], [None] * len(chunk))))
    layers = encoder.lm.layers
    encoder.lm.config._attn_implementation = encoder.attention  # the same attention as the stage  # noqa: SLF001
    start = time.perf_counter()
    with torch.inference_mode():
        for images, tokens in batches:
            masks = [torch.ones(len(tokens.spans), dtype=torch.bool, device=encoder.device)] * len(images)
            embs, pad, att = encoder.model.embed_prefix(images, masks, tokens.ids, tokens.mask)
            encoder.lm.layers = layers[: encoder.layer + 1]
            try:
                encoder.lm.forward(inputs_embeds=embs, attention_mask=prepare_attention_masks_4d(
                    make_att_2d_masks(pad, att)), position_ids=torch.cumsum(pad, 1) - 1, use_cache=False)
            finally:
                encoder.lm.layers = layers
    if encoder.device.type == "cuda":
        torch.cuda.synchronize()
    return len(pairs) / (time.perf_counter() - start)


def full_size(batch_size: int, steps: int, attention: str) -> None:
    """Full-size random-init pi05 in bf16 at layer 12 (no weights needed): samples/s and achieved TFLOP/s."""
    import numpy as np
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    from premover_data.backbones.pi05 import Pi05Prefix
    from premover_data.backbones.tiny import image_features
    from premover_data.backbones.tokenizer import SplintrGemma

    config = PI05Config(device="cuda", dtype="bfloat16", input_features=image_features(),
                        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(7,))})
    with torch.device("cuda"):
        policy = PI05Policy(config).eval()
    encoder = Pi05Prefix(policy, SplintrGemma(), layer=12, attention=attention)
    rng = np.random.default_rng(0)
    views = {v: rng.integers(0, 256, (batch_size, 224, 224, 3), dtype=np.uint8) for v in encoder.views}
    prompt = "put the white mug on the left plate and put the yellow and white mug on the right plate " * 3
    prefixes = [" ".join(prompt.split()[: 36 + i % 4]) for i in range(batch_size)]  # ~48 tokens
    tokens = encoder.tokenize(prefixes, [None] * batch_size)
    embs, masks = encoder.embed_images(views)
    for _ in range(2):
        encoder.hidden(embs, masks, tokens)
    torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(steps):
        encoder.hidden(embs, masks, tokens)
    torch.cuda.synchronize()
    rate = steps * batch_size / (time.perf_counter() - start)
    print(f"full-size pi05, bf16, layer 12, {tokens.ids.shape[1]} text tokens, batch {batch_size}: "
          f"{rate:.1f} samples/s (language model, SigLIP reused), {rate * FLOP_PER_SAMPLE_FULL / 1e12:.0f} TFLOP/s; "
          f"{rate / 200:.2f}x the ~200 samples/s ceiling of one H100")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=Path, default=Path("data/frames"))
    parser.add_argument("--prefixes", type=Path, default=Path("data/prefixes"))
    parser.add_argument("--checkpoint", default="data/backbone")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--full-size", action="store_true")
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--attention", default="eager", help="eager (LeRobot's inference) or sdpa")
    args = parser.parse_args()
    if args.full_size:
        return full_size(args.batch_size, args.steps, args.attention)

    from premover_data.artifacts.frames import Frames
    from premover_data.artifacts.prefixes import Prefixes
    from premover_data.stages.base import execute
    from premover_data.stages.cache_hidden import CacheConfig, CacheStage

    config = CacheConfig(checkpoint=args.checkpoint, batch_size=args.batch_size, attention=args.attention)
    frames, pairs = Frames(args.frames).read_shard(0), Prefixes(args.prefixes).read_shard(0)
    with tempfile.TemporaryDirectory() as tmp:
        stage = CacheStage(config, Path(tmp), args.frames, args.prefixes)
        job = stage.plan().jobs[0]
        with stage.worker() as state:
            encoder = state.get()
            raw = raw_forward_rate(encoder, frames, pairs, args.batch_size)
            start = time.perf_counter()
            result = execute(stage, state, job)  # the stage's own per-shard work, the same core every executor runs
            cached = result.rows / (time.perf_counter() - start)
        size = result.stats["bytes"]
    print(f"{len(pairs)} pairs (one shard), batch {args.batch_size}, width {encoder.width}, {encoder.dtype}, "
          f"{args.attention} attention")
    print(f"raw backbone forward  {raw:7.2f} samples/s")
    print(f"cache-hidden          {cached:7.2f} samples/s   cache / raw: {cached / raw:.2f}x (target >= 0.8x)")
    print(f"bytes per sample      {size / len(pairs):,.0f}")


if __name__ == "__main__":
    main()
