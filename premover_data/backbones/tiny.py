"""A tiny random-init pi0.5 of LeRobot's exact architecture, for tests and the embedded default.

LeRobot's `PI05Pytorch` hard-codes Gemma 2B / SigLIP So400m (`get_gemma_config`, and fixed SigLIP sizes written
into the PaliGemma config). `shrunk()` replaces exactly those sizes while LeRobot's own classes are built, so the
model is LeRobot's code path with small widths (same depth: layer 12 exists in both). The checkpoint is written with
LeRobot's `save_pretrained` plus `premover_backbone.json` naming the sizes, and loads through the same loader as a
real checkpoint (`backbones.pi05.load_policy`), which re-applies the sizes.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from premover_data.backbones.checkpoint import MARKER


@dataclass(frozen=True)
class TinySizes:
    width: int = 64  # Gemma 2B: 2048
    mlp_dim: int = 128
    num_heads: int = 2
    head_dim: int = 32
    depth: int = 18  # as Gemma 2B, so the same layers exist
    expert_width: int = 32  # Gemma 300M: 1024
    expert_mlp_dim: int = 64
    expert_head_dim: int = 32  # = head_dim, as in pi05 (256 both): the expert attends to the prefix's cached keys
    vision_width: int = 32  # So400m: 1152
    vision_mlp_dim: int = 64
    vision_layers: int = 2
    vision_heads: int = 2


@contextlib.contextmanager
def shrunk(sizes: TinySizes):
    """While active, LeRobot's pi05 builds a model of these sizes."""
    from lerobot.policies.pi05 import modeling_pi05 as m

    def gemma_config(variant: str):
        if variant == "gemma_2b":
            return m.GemmaConfig(width=sizes.width, depth=sizes.depth, mlp_dim=sizes.mlp_dim,
                                 num_heads=sizes.num_heads, num_kv_heads=1, head_dim=sizes.head_dim)
        return m.GemmaConfig(width=sizes.expert_width, depth=sizes.depth, mlp_dim=sizes.expert_mlp_dim,
                             num_heads=sizes.num_heads, num_kv_heads=1, head_dim=sizes.expert_head_dim)

    original_vlm, original_gemma = m.PaliGemmaForConditionalGenerationWithPiGemma, m.get_gemma_config

    def vlm(config):  # LeRobot writes So400m's sizes into the config just before this call
        vision = config.vision_config
        vision.hidden_size, vision.intermediate_size = sizes.vision_width, sizes.vision_mlp_dim
        vision.num_hidden_layers, vision.num_attention_heads = sizes.vision_layers, sizes.vision_heads
        vision.projection_dim = sizes.width
        return original_vlm(config=config)

    m.PaliGemmaForConditionalGenerationWithPiGemma, m.get_gemma_config = vlm, gemma_config
    try:
        yield
    finally:
        m.PaliGemmaForConditionalGenerationWithPiGemma, m.get_gemma_config = original_vlm, original_gemma


LIBERO_CAMERAS = ("observation.images.image", "observation.images.wrist_image")  # LeRobot's LIBERO datasets
STATE_DIM, ACTION_DIM = 8, 7


def image_features(cameras: tuple[str, ...] = LIBERO_CAMERAS) -> dict:
    from lerobot.configs.types import FeatureType, PolicyFeature

    features = {name: PolicyFeature(type=FeatureType.VISUAL, shape=(3, 224, 224)) for name in cameras}
    features["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))
    return features


def dataset_stats(seed: int = 0) -> dict:
    """Every statistic LeRobot's datasets record, for state and action, seeded (a processor's normaliser reads the
    ones its mapping names)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    stats = {}
    for key, dim in (("observation.state", STATE_DIM), ("action", ACTION_DIM)):
        mean, std = rng.normal(0, 0.3, dim), rng.uniform(0.05, 0.5, dim)
        stats[key] = {"mean": mean, "std": std, "min": mean - 3 * std, "max": mean + 3 * std,
                      "q01": mean - 2 * std, "q10": mean - std, "q50": mean, "q90": mean + std, "q99": mean + 2 * std}
    return {k: {s: np.asarray(v, dtype=np.float32) for s, v in d.items()} for k, d in stats.items()}


def save_lerobot_processor(config, out: Path, seed: int = 0) -> None:
    """LeRobot's own pi05 pre/post-processors (`make_pi05_pre_post_processors`) saved beside the weights, as
    lerobot-train saves them. PaliGemma's tokenizer is gated, so its loading is answered with ours; the saved config
    names the real one, as a LeRobot checkpoint's does."""
    from lerobot.policies.pi05.processor_pi05 import make_pi05_pre_post_processors
    from lerobot.processor import tokenizer_processor

    from premover_data.backbones.tokenizer import PipelineTokenizer, SplintrGemma

    class Offline:
        @staticmethod
        def from_pretrained(_name, *args, **kwargs):
            return PipelineTokenizer(SplintrGemma())

    original, tokenizer_processor.AutoTokenizer = tokenizer_processor.AutoTokenizer, Offline
    try:
        pre, post = make_pi05_pre_post_processors(config, dataset_stats(seed))
    finally:
        tokenizer_processor.AutoTokenizer = original
    pre.save_pretrained(out)
    post.save_pretrained(out)


NORM_STATS_FILE = "assets/premover/tiny/norm_stats.json"  # where openpi's conversion puts assets/<asset_id>/


def make_tiny_checkpoint(out: Path, seed: int = 0, sizes: TinySizes = TinySizes(),
                         cameras: tuple[str, ...] = LIBERO_CAMERAS, state_normalization: str | None = None,
                         norm_stats: dict | None = None) -> Path:
    """Write a seeded random-init tiny pi05 checkpoint to `out` (idempotent for its arguments). `cameras`: the image
    slots' names, in order. `state_normalization` (MEAN_STD, QUANTILES, ...): also save LeRobot's preprocessor with
    that state normalisation, as a LeRobot-trained checkpoint carries it; None: weights and config alone, as a
    checkpoint converted from openpi. `norm_stats` (backbones/actions.py: `norm_stats_from`): openpi's statistics,
    written where openpi's conversion writes them, so its actions are un-normalised as an openpi checkpoint's."""
    import torch
    from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    out = Path(out)
    record = {"kind": "tiny-random-init", "seed": seed, "sizes": asdict(sizes)}
    if tuple(cameras) != LIBERO_CAMERAS or state_normalization is not None:
        record |= {"cameras": list(cameras), "state_normalization": state_normalization}
    if norm_stats is not None:
        from premover_data.io import config_hash

        record["norm_stats"] = config_hash({k: {s: [float(x) for x in v] for s, v in d.items()}
                                            for k, d in norm_stats.items()})
    marker = out / MARKER
    if marker.is_file() and json.loads(marker.read_text()) == record and (out / "model.safetensors").is_file():
        return out
    torch.manual_seed(seed)
    config = PI05Config(device="cpu", dtype="float32", input_features=image_features(tuple(cameras)),
                        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))})
    if state_normalization is not None:
        config.normalization_mapping["STATE"] = NormalizationMode(state_normalization)
    with shrunk(sizes):
        policy = PI05Policy(config)
    with building(out) as build:
        policy.save_pretrained(build)
        if state_normalization is not None:
            save_lerobot_processor(config, build, seed)
        if norm_stats is not None:
            from premover_data.backbones.actions import write_norm_stats

            write_norm_stats(norm_stats, build / NORM_STATS_FILE)
        (build / MARKER).write_text(json.dumps(record, indent=2) + "\n")
    return out


@contextlib.contextmanager
def building(out: Path):
    """A folder beside `out` to write a checkpoint into; its files then replace their namesakes in `out`, the marker
    last, so a stopped build leaves the folder as it was (or, stopped while moving, with the old marker, which no
    longer matches: the next call builds again). A killed build's folder is removed by the next call."""
    import os
    import shutil

    for stale in out.parent.glob(f".{out.name}.*.building"):
        shutil.rmtree(stale, ignore_errors=True)
    build = out.parent / f".{out.name}.{os.getpid()}.building"
    build.mkdir(parents=True)
    try:
        yield build
        files = sorted((p for p in build.rglob("*") if p.is_file()), key=lambda p: p.name == MARKER)
        for path in files:
            target = out / path.relative_to(build)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)
    finally:
        shutil.rmtree(build, ignore_errors=True)
