"""One premover policy step (LeRobot's pi05 action forward with the layer-k hook, the heads and the injection)
against a plain pi05 step (LeRobot's `predict_action_chunk`), on the same checkpoint, observation and noise, in one
run.

    .venv/bin/python benchmarks/rollout_bench.py [--checkpoint data/backbone --heads data/heads/heads.safetensors]
    .venv/bin/python benchmarks/rollout_bench.py --full-size   # full-size random-init pi05 (bf16 on a GPU)
    .venv/bin/python benchmarks/rollout_bench.py --episodes 4  # the rollout stage: --workers 2 against 1

Target: a premover step at most 1.10x a plain step (the hook and two small MLPs are all it adds). With
--episodes, the same episodes (LIBERO libero_spatial task 0, premover, 24 steps) run through the stage with one
worker and with two, and the episodes/s of each are printed with their ratio (bound: the cores, and one
worker's own threads).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def interleaved(first, second, repeats: int, sync) -> tuple[float, float]:
    """Mean seconds of each, run alternately after one warm-up each, so drift in the machine (memory pressure,
    clocks, other load) falls on both alike."""
    first(), second()
    sync()
    totals = [0.0, 0.0]
    for _ in range(repeats):
        for i, fn in enumerate((first, second)):
            start = time.perf_counter()
            fn()
            sync()
            totals[i] += time.perf_counter() - start
    return totals[0] / repeats, totals[1] / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="data/backbone")
    parser.add_argument("--heads", type=Path, default=Path("data/heads/heads.safetensors"))
    parser.add_argument("--full-size", action="store_true", help="full-size random-init pi05 and heads (bf16 on a "
                                                                 "GPU, fp32 on a CPU: about 15 GB)")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=0, help="also time the stage: N episodes, 1 vs 2 workers")
    args = parser.parse_args()
    if args.episodes:
        episodes_per_second(args)
        return

    import numpy as np
    import torch

    from premover_data.backbones.pi05 import Pi05Prefix, load_policy
    from premover_data.backbones.tokenizer import SplintrGemma
    from premover_data.heads.model import HeadsConfig, PremoverHeads
    from premover_data.rollout.policy import PremoverPolicy

    device = "cuda" if torch.cuda.is_available() else "cpu"
    if args.full_size:
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot.policies.pi05.configuration_pi05 import PI05Config
        from lerobot.policies.pi05.modeling_pi05 import PI05Policy

        from premover_data.backbones.tiny import image_features

        config = PI05Config(device=device, dtype="bfloat16" if device == "cuda" else "float32",
                            input_features=image_features(),
                            output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(7,))})
        policy = PI05Policy(config).eval()
        heads = PremoverHeads(HeadsConfig(width=2048)).to(device).eval()
    else:
        from premover_data.artifacts.heads import load_heads

        policy = load_policy(args.checkpoint, device=device)
        heads = load_heads(args.heads).to(device)
    prefix = Pi05Prefix(policy, SplintrGemma(), layer=12)
    premover = PremoverPolicy(policy, heads, prefix, alpha=0.2)
    rng = np.random.default_rng(0)
    batch = {name: torch.as_tensor(rng.random((1, 3, 224, 224), dtype=np.float32), device=device)
             for name, view in zip(policy.config.image_features, prefix.slots) if view}
    batch["observation.state"] = torch.zeros((1, 8), device=device)
    tokens = prefix.tokenize(["pick up the black bowl between the plate and the ramekin"], [None])
    noise = torch.randn((1, policy.config.chunk_size, policy.config.max_action_dim), device=device)
    full = {**batch, "observation.language.tokens": tokens.ids, "observation.language.attention_mask": tokens.mask}
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    premover.step(batch, tokens, noise=noise)  # a focus map, so the injection runs in the timed steps

    def plain_step():
        with torch.inference_mode():
            policy.predict_action_chunk(full, noise=noise)

    plain, with_heads = interleaved(plain_step, lambda: premover.step(batch, tokens, noise=noise), args.repeats,
                                    sync)
    print(f"{'full-size' if args.full_size else args.checkpoint} pi05 on {device}, {args.repeats} steps each")
    print(f"plain pi05 step      {plain * 1000:8.1f} ms")
    print(f"premover step        {with_heads * 1000:8.1f} ms   {with_heads / plain:.3f}x plain (target <= 1.10x)")


def episodes_per_second(args) -> None:
    import os
    import tempfile

    from premover_data import api
    from premover_data.stages.rollout import RolloutConfig

    config = RolloutConfig(checkpoint=args.checkpoint, tasks=(0,), episodes=tuple(range(15, 15 + args.episodes)),
                           protocols=("premover",), steps_per_token=1, max_steps=24, device="cpu")
    rates = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            api.rollout(args.heads, Path(out), config, workers=workers)
            rates[workers] = args.episodes / (time.perf_counter() - start)
    print(f"rollout stage, {args.episodes} premover episodes of 24 steps, {os.cpu_count()} cores")
    for workers, rate in rates.items():
        print(f"--workers {workers}   {rate:6.3f} episodes/s   {rate / rates[1]:.2f}x one worker")


if __name__ == "__main__":
    main()
