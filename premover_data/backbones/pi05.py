"""pi0.5 through LeRobot's `pi05` policy: the prefix as the policy builds it, run to one language-model layer.

The prefix is [SigLIP(view 0): 256 tokens | SigLIP(view 1): 256 | language tokens] with full bidirectional
attention inside it, so image-patch hidden states depend on the text: every (frame, prefix) pair needs its own
language-model forward, while a frame's SigLIP embeddings are computed once and reused for its prefixes. Only
layers 0..k run (`layer=k` is the output of `language_model.layers[k]`, i.e. `hidden_states[k + 1]` of a full
forward with `output_hidden_states`).
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from premover_data.backbones.options import DEFAULT_LAYER, PromptFormat
from premover_data.errors import ConfigError

STATE_BINS = 256


def load_policy(checkpoint: str | Path, device: str = "cpu", dtype: torch.dtype | None = None):
    """A pi05 policy from a local checkpoint directory or a hub id (LeRobot's `from_pretrained`). A tiny checkpoint
    (`premover_backbone.json`) is built with its own sizes."""
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    from premover_data.backbones.tiny import MARKER, TinySizes, shrunk

    marker = Path(checkpoint) / MARKER
    sizes = shrunk(TinySizes(**json.loads(marker.read_text())["sizes"])) if marker.is_file() else contextlib.nullcontext()
    with sizes:
        policy = PI05Policy.from_pretrained(str(checkpoint))
    policy.eval()
    policy.requires_grad_(False)
    policy.to(device=device, dtype=dtype) if dtype is not None else policy.to(device)
    return policy


@dataclass(frozen=True)
class CheckpointFacts:
    """What a checkpoint's config.json says, read without loading its weights."""

    width: int  # the language model's hidden width d
    image_views: int  # the image features the policy takes


def checkpoint_facts(checkpoint: str | Path) -> CheckpointFacts:
    """Width and camera count from config.json (a local directory, else the hub snapshot's); a tiny checkpoint's
    width from its premover_backbone.json."""
    from lerobot.policies.pi05.modeling_pi05 import get_gemma_config

    from premover_data.backbones.tiny import MARKER

    local = Path(checkpoint)
    if local.is_dir():
        config_file = local / "config.json"
    else:
        from huggingface_hub import hf_hub_download

        config_file = Path(hf_hub_download(str(checkpoint), "config.json"))
    try:
        config = json.loads(config_file.read_text())
        views = sum(f.get("type") == "VISUAL" for f in config["input_features"].values())
        tiny = local / MARKER
        width = (json.loads(tiny.read_text())["sizes"]["width"] if tiny.is_file()
                 else get_gemma_config(config["paligemma_variant"]).width)
    except (OSError, json.JSONDecodeError, KeyError, AttributeError) as exc:
        raise ConfigError(f"{config_file}: not a pi05 checkpoint config ({exc.__class__.__name__}: {exc})") from None
    return CheckpointFacts(int(width), int(views))


def prompt_text(prefix: str, state: np.ndarray | None, prompt_format: str) -> tuple[str, int]:
    """The prompt string and where the instruction prefix starts in it.

    lerobot: LeRobot's pi05 processor, `Task: {text}, State: {256-bin state};\\nAction: ` (state in [-1, 1]).
    openpi: openpi's pi05_libero, the text alone followed by a separately tokenized "\\n"."""
    cleaned = prefix.strip().replace("_", " ").replace("\n", " ")
    if prompt_format == "lerobot":
        bins = np.digitize(state, bins=np.linspace(-1, 1, STATE_BINS + 1)[:-1]) - 1  # exactly as LeRobot
        return f"Task: {cleaned}, State: {' '.join(map(str, bins))};\nAction: ", len("Task: ")
    if prompt_format == "openpi":
        return cleaned, 0
    raise ConfigError(f"prompt format must be one of {', '.join(PromptFormat)}, not {prompt_format!r}")


@dataclass(frozen=True)
class Tokens:
    ids: torch.Tensor  # (B, T) right-padded
    mask: torch.Tensor  # (B, T) bool
    spans: list[tuple[int, int]]  # per row: [start, end) token positions of the instruction prefix's own tokens


class Pi05Prefix:
    """LeRobot pi05's prefix embedding and language model, stopped after layer `layer`."""

    def __init__(self, policy, tokenizer, layer: int = DEFAULT_LAYER, prompt_format: str = "openpi",
                 attention: str = "eager"):
        self.model = policy.model
        self.config = policy.config
        self.tokenizer = tokenizer
        self.prompt_format = prompt_format
        self.lm = self.model.paligemma_with_expert.paligemma.model.language_model
        if not 0 <= layer < len(self.lm.layers):
            raise ConfigError(f"--layer {layer} outside the backbone's 0..{len(self.lm.layers) - 1}")
        self.layer = layer
        # eager: what LeRobot's pi05 runs the prefix with at inference (`sample_actions`); sdpa is faster, and equal
        # to float tolerance
        self.attention = attention
        self.image_keys = list(self.config.image_features)
        self.device = next(policy.parameters()).device
        self.dtype = self.lm.layers[0].self_attn.q_proj.weight.dtype

    @property
    def width(self) -> int:
        return self.lm.config.hidden_size

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> (B, 3, 224, 224) float in [-1, 1], as LeRobot's pi05 `_preprocess_images`."""
        from lerobot.policies.common.vla_utils import resize_with_pad_torch

        img = torch.as_tensor(images, device=self.device).to(torch.float32) / 255.0
        if tuple(img.shape[1:3]) != tuple(self.config.image_resolution):
            img = resize_with_pad_torch(img, *self.config.image_resolution)
        return (img * 2.0 - 1.0).permute(0, 3, 1, 2)

    @torch.inference_mode()
    def embed_images(self, views: list[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """SigLIP embeddings of each frame's views, concatenated: (F, V*256, d), and their pad mask. Views the
        checkpoint expects beyond those given are -1 images with a zero mask, as LeRobot pads missing cameras."""
        embs, masks = [], []
        for i, _ in enumerate(self.image_keys):
            if i < len(views):
                img = self.preprocess(views[i])
                valid = torch.ones(img.shape[0], dtype=torch.bool, device=self.device)
            else:
                img = -torch.ones_like(img)
                valid = torch.zeros_like(valid)
            emb = self.model.paligemma_with_expert.embed_image(img)
            embs.append(emb)
            masks.append(valid[:, None].expand(emb.shape[0], emb.shape[1]))
        return torch.cat(embs, dim=1), torch.cat(masks, dim=1)

    def tokenize(self, prefixes: list[str], states: list[np.ndarray | None]) -> Tokens:
        """Token ids padded on the right to the batch's longest prompt (padding does not change the hidden states
        of real tokens), and each prompt's instruction-prefix token span, from the tokenizer's character offsets."""
        rows, spans = [], []
        for prefix, state in zip(prefixes, states):
            text, start = prompt_text(prefix, state, self.prompt_format)
            end = start + len(prefix.strip())
            enc = self.tokenizer.encode(text, add_bos=True)
            ids = enc.ids + (self.tokenizer.encode("\n", add_bos=False).ids if self.prompt_format == "openpi" else [])
            inside = [i for i, (a, b) in enumerate(enc.spans) if b > start and a < end and b > a]
            spans.append((inside[0], inside[-1] + 1) if inside else (0, 0))
            rows.append(ids)
        longest = max(map(len, rows))
        ids = torch.zeros((len(rows), longest), dtype=torch.long)
        mask = torch.zeros((len(rows), longest), dtype=torch.bool)
        for i, row in enumerate(rows):
            ids[i, :len(row)] = torch.tensor(row)
            mask[i, :len(row)] = True
        return Tokens(ids.to(self.device), mask.to(self.device), spans)

    @torch.inference_mode()
    def hidden(self, image_embs: torch.Tensor, image_masks: torch.Tensor, tokens: Tokens) -> torch.Tensor:
        """(B, N_img + T, d) hidden states after layer `layer`, for prefixes whose frames' image embeddings are given
        row by row (repeat a frame's row for each of its prefixes)."""
        from lerobot.policies.common.vla_utils import make_att_2d_masks, prepare_attention_masks_4d

        lang = self.model.paligemma_with_expert.embed_language_tokens(tokens.ids)
        embs = torch.cat([image_embs.to(lang.dtype), lang], dim=1)
        pad = torch.cat([image_masks, tokens.mask], dim=1)
        att = torch.zeros_like(pad)  # 0: bidirectional inside the prefix, as LeRobot's embed_prefix
        att_4d = prepare_attention_masks_4d(make_att_2d_masks(pad, att))
        positions = torch.cumsum(pad, dim=1) - 1
        self.lm.config._attn_implementation = self.attention  # noqa: SLF001
        captured = {}

        def grab(_module, _inputs, output):
            captured["h"] = output[0] if isinstance(output, tuple) else output

        layers = self.lm.layers
        handle = layers[self.layer].register_forward_hook(grab)
        self.lm.layers = layers[: self.layer + 1]  # the later layers are not computed
        try:
            with torch.inference_mode():
                self.lm.forward(inputs_embeds=embs, attention_mask=att_4d, position_ids=positions, use_cache=False)
        finally:
            self.lm.layers = layers
            handle.remove()
        return captured["h"]
