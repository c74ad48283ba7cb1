"""pi0.5 through LeRobot's `pi05` policy: the prefix as the policy builds it, run to one language-model layer.

The prefix is [SigLIP(view 0): 256 tokens | SigLIP(view 1): 256 | language tokens] with full bidirectional
attention inside it, so image-patch hidden states depend on the text: every (frame, prefix) pair needs its own
language-model forward, while a frame's SigLIP embeddings are computed once and reused for its prefixes. Only
layers 0..k run (`layer=k` is the output of `language_model.layers[k]`, i.e. `hidden_states[k + 1]` of a full
forward with `output_hidden_states`).
"""

from __future__ import annotations

import contextlib
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from premover_data.backbones.cameras import camera_slots, views_of
from premover_data.backbones.checkpoint import Checkpoint, resolve
from premover_data.backbones.options import DEFAULT_LAYER
from premover_data.backbones.prompts import OpenpiPrompts
from premover_data.errors import ConfigError
from premover_data.transforms.steps import ModelInput

PRECISIONS = ("bfloat16", "float32")  # LeRobot's pi05 `dtype`


ACTION_EXPERT = ("gemma_expert.", "action_out_proj.")  # pi05's action expert and its action head


def check_action_expert(checkpoint: Checkpoint | str) -> None:
    """Refuse, from the weight file's header alone, a checkpoint that cannot act: one without pi05's action expert
    (a PaliGemma backbone, a prefix-only export). Caching hidden states needs only the prefix; a rollout needs
    both."""
    from safetensors import safe_open

    weights = resolve(checkpoint).weights
    with safe_open(str(weights), framework="pt") as f:
        keys = list(f.keys())
    missing = [part for part in ACTION_EXPERT if not any(part in k for k in keys)]
    if missing:
        raise ConfigError(f"{checkpoint}: has no action expert (no {' and no '.join(missing)} tensors in {weights.name}"
                          f"): a rollout needs pi05's full policy, not only its backbone")


def policy_keys(policy, stored: list[str]) -> dict[str, str]:
    """policy parameter name -> the stored tensor LeRobot's `from_pretrained` loads into it, through LeRobot's own
    key fixes (renames, the tied lm_head). Each stored tensor is stood in for by its index."""
    with quiet_logging():  # LeRobot's key fixes log each odd key; they are checked here instead
        fixed = policy._fix_pytorch_state_dict_keys({k: torch.tensor(i) for i, k in enumerate(stored)},  # noqa: SLF001
                                                    policy.config)
    return {(k if k.startswith("model.") else f"model.{k}"): stored[int(v)] for k, v in fixed.items()}


def check_loaded(policy, weights: Path, said: str = "") -> None:
    """Refuse a policy any of whose parameters did not come from `weights`: LeRobot's `from_pretrained` prints a
    message and returns a partly or wholly random-init policy on missing, unexpected or mis-shaped keys, and when it
    cannot read the file at all. Keys and shapes are compared for every tensor, and values for a seeded row of
    each (the stored row cast to the loaded dtype, as loading casts it). `said`: LeRobot's last printed line."""
    from safetensors import safe_open

    state = policy.state_dict()
    try:
        with safe_open(str(weights), framework="pt") as f:
            stored = list(f.keys())
            shapes = {k: tuple(f.get_slice(k).get_shape()) for k in stored}
            expected = policy_keys(policy, stored)
            kinds = {"parameters missing": sorted(state.keys() - expected.keys()),
                     "unexpected tensors": sorted(expected.keys() - state.keys()),
                     "tensors of the wrong shape": sorted(k for k in state.keys() & expected.keys()
                                                          if tuple(state[k].shape) != shapes[expected[k]])}
            rng = np.random.default_rng(0)
            differ = []
            for key in sorted(state.keys() & expected.keys()):
                loaded = state[key]
                if key in kinds["tensors of the wrong shape"]:
                    continue
                if loaded.ndim == 0:
                    row, part = f.get_tensor(expected[key]), loaded
                else:
                    i = int(rng.integers(loaded.shape[0]))
                    row, part = f.get_slice(expected[key])[i:i + 1], loaded[i:i + 1]
                if not torch.equal(row.to(device=part.device, dtype=part.dtype), part):
                    differ.append(key)
            kinds["tensors whose values differ from the file"] = differ
    except Exception as exc:  # noqa: BLE001 - safetensors raises several kinds for a damaged file
        raise ConfigError(f"{weights}: not a readable safetensors file ({exc.__class__.__name__}: {exc})") from None
    if any(kinds.values()):
        found = "; ".join(f"{len(keys)} {what} (first: {keys[0]})" for what, keys in kinds.items() if keys)
        lerobot = f"; LeRobot said: {said}" if said else ""
        raise ConfigError(f"{weights}: LeRobot's pi05 did not load it: {found}{lerobot}; refusing a partly "
                          f"random-init policy")


@contextlib.contextmanager
def quiet_logging():
    logging.disable(logging.WARNING)
    try:
        yield
    finally:
        logging.disable(logging.NOTSET)


def default_precision(device: str) -> str:
    """LeRobot's bfloat16 policy on a GPU, float32 on a CPU."""
    return "bfloat16" if str(device).startswith("cuda") else "float32"


def load_policy(checkpoint: Checkpoint | str | Path, device: str = "cpu", precision: str = "float32"):
    """A pi05 policy from a local checkpoint directory or a hub id, through LeRobot's `from_pretrained` with LeRobot's
    own dtype policy (`bfloat16`: the vision tower, projector and norms stay float32), every parameter checked to
    come from the checkpoint. A tiny checkpoint (`premover_backbone.json`) is built with its own sizes."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    from premover_data.backbones.tiny import TinySizes, shrunk

    if precision not in PRECISIONS:
        raise ConfigError(f"dtype must be one of {', '.join(PRECISIONS)} (LeRobot's pi05), not {precision!r}")
    checkpoint = resolve(checkpoint)
    weights = checkpoint.weights
    config = PreTrainedConfig.from_pretrained(str(checkpoint))
    config.device, config.dtype = device, precision
    tiny = checkpoint.tiny
    sizes = shrunk(TinySizes(**tiny["sizes"])) if tiny is not None else contextlib.nullcontext()
    printed = io.StringIO()
    # LeRobot prints its load log and logs each odd key: check_loaded decides, and quotes it when it refuses
    with sizes, contextlib.redirect_stdout(printed), quiet_logging():
        policy = PI05Policy.from_pretrained(str(checkpoint), config=config)
    said = [line.strip() for line in printed.getvalue().splitlines() if line.strip()]
    check_loaded(policy, weights, said[-1] if said else "")
    policy.eval()
    policy.requires_grad_(False)
    return policy


@dataclass(frozen=True)
class Tokens:
    ids: torch.Tensor  # (B, T) right-padded
    mask: torch.Tensor  # (B, T) bool
    spans: list[tuple[int, int]]  # per row: [start, end) token positions of the instruction prefix's own tokens


class Pi05Prefix:
    """LeRobot pi05's prefix embedding and language model, stopped after layer `layer`."""

    def __init__(self, policy, tokenizer, layer: int = DEFAULT_LAYER, prompts=None, attention: str = "eager"):
        self.policy = policy
        self.model = policy.model
        self.config = policy.config
        self.tokenizer = tokenizer
        self.prompts = prompts if prompts is not None else OpenpiPrompts()
        self.lm = self.model.paligemma_with_expert.paligemma.model.language_model
        if not 0 <= layer < len(self.lm.layers):
            raise ConfigError(f"--layer {layer} outside the backbone's 0..{len(self.lm.layers) - 1}")
        self.layer = layer
        # eager: what LeRobot's pi05 runs the prefix with at inference (`sample_actions`); sdpa is faster, and equal
        # to float tolerance
        self.attention = attention
        self.slots = camera_slots(self.config.image_features)
        self.views = views_of(self.slots)
        self.device = next(policy.parameters()).device
        self.dtype = self.lm.layers[0].self_attn.q_proj.weight.dtype

    @property
    def width(self) -> int:
        return self.lm.config.hidden_size

    @property
    def model_input(self) -> ModelInput:
        """(B, H, W, 3) uint8 -> (B, 3, 224, 224) float in [-1, 1], as LeRobot's pi05 `_preprocess_images`."""
        return ModelInput(tuple(self.config.image_resolution), self.device)

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        return self.model_input(images)

    def embedding_order(self) -> list[str | None]:
        """The views in the order their embeddings enter the prefix: LeRobot embeds the present slots first, in the
        checkpoint's order, then one -1 image per missing slot."""
        present = [v for v in self.slots if v is not None]
        return present + [None] * (len(self.slots) - len(present))

    @torch.inference_mode()
    def embed_images(self, views: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """SigLIP embeddings of each frame's views (`views`: view name -> (F, H, W, 3) uint8), concatenated in
        `embedding_order()`: (F, slots*256, d), and their pad mask (zero for missing slots)."""
        embs, masks = [], []
        for view in self.embedding_order():
            if view is not None:
                img = self.preprocess(views[view])
                valid = torch.ones(img.shape[0], dtype=torch.bool, device=self.device)
            else:
                img, valid = -torch.ones_like(img), torch.zeros_like(valid)
            emb = self.model.paligemma_with_expert.embed_image(img)
            embs.append(emb)
            masks.append(valid[:, None].expand(emb.shape[0], emb.shape[1]))
        return torch.cat(embs, dim=1), torch.cat(masks, dim=1)

    def view_tokens(self, tokens_per_slot: int) -> torch.Tensor:
        """Positions, in the prefix, of the image tokens of `self.views` in VIEWS order (what the cache stores)."""
        order = self.embedding_order()
        return torch.cat([torch.arange(tokens_per_slot) + order.index(v) * tokens_per_slot
                          for v in self.views]).to(self.device)

    def tokenize(self, prefixes: list[str], states: list[np.ndarray | None], pad_to: int = 0) -> Tokens:
        """Token ids padded on the right to the batch's longest prompt, or to `pad_to` when longer (padding does
        not change the hidden states of real tokens), and each prompt's instruction-prefix token span, from the
        tokenizer's character offsets."""
        rows, spans = [], []
        newline = self.tokenizer.encode("\n", add_bos=False).ids if self.prompts.newline_suffix else []
        for prefix, (text, start) in zip(prefixes, self.prompts(prefixes, states)):
            end = start + len(prefix.strip())
            enc = self.tokenizer.encode(text, add_bos=True)
            inside = [i for i, (a, b) in enumerate(enc.spans) if b > start and a < end and b > a]
            spans.append((inside[0], inside[-1] + 1) if inside else (0, 0))
            rows.append(enc.ids + newline)
        longest = max(*map(len, rows), pad_to)
        ids = torch.zeros((len(rows), longest), dtype=torch.long)
        mask = torch.zeros((len(rows), longest), dtype=torch.bool)
        for i, row in enumerate(rows):
            ids[i, :len(row)] = torch.tensor(row)
            mask[i, :len(row)] = True
        return Tokens(ids.to(self.device), mask.to(self.device), spans)

    @property
    def depth(self) -> int:
        return len(self.lm.layers)

    def hidden(self, image_embs: torch.Tensor, image_masks: torch.Tensor, tokens: Tokens) -> torch.Tensor:
        """(B, N_img + T, d) hidden states after layer `layer`, for prefixes whose frames' image embeddings are given
        row by row (repeat a frame's row for each of its prefixes)."""
        return self.hidden_layers(image_embs, image_masks, tokens, [self.layer])[self.layer]

    @torch.inference_mode()
    def hidden_layers(self, image_embs: torch.Tensor, image_masks: torch.Tensor, tokens: Tokens,
                      layers) -> dict[int, torch.Tensor]:
        """`hidden` after each of `layers`, from one forward run to the last of them."""
        from lerobot.policies.common.vla_utils import make_att_2d_masks, prepare_attention_masks_4d

        lang = self.model.paligemma_with_expert.embed_language_tokens(tokens.ids)
        embs = torch.cat([image_embs.to(lang.dtype), lang], dim=1)
        pad = torch.cat([image_masks, tokens.mask], dim=1)
        att = torch.zeros_like(pad)  # 0: bidirectional inside the prefix, as LeRobot's embed_prefix
        att_4d = prepare_attention_masks_4d(make_att_2d_masks(pad, att))
        positions = torch.cumsum(pad, dim=1) - 1
        self.lm.config._attn_implementation = self.attention  # noqa: SLF001
        captured = {}

        def grab(layer):
            def hook(_module, _inputs, output):
                captured[layer] = output[0] if isinstance(output, tuple) else output
            return hook

        every = self.lm.layers
        handles = [every[k].register_forward_hook(grab(k)) for k in layers]
        self.lm.layers = every[: max(layers) + 1]  # the later layers are not computed
        try:
            with torch.inference_mode():
                self.lm.forward(inputs_embeds=embs, attention_mask=att_4d, position_ids=positions, use_cache=False)
        finally:
            self.lm.layers = every
            for handle in handles:
                handle.remove()
        return captured


def pooled_inputs(every: dict[int, torch.Tensor], row: int, image_tokens: torch.Tensor, n_img: int,
                  visible: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Recipe v2's readiness inputs of one batch row, each (layers, d), in `every`'s layer order and dtype: per
    layer, the mean of its image-token states and the mean of its visible prompt-token states (`visible`: the
    prompt's mask, padding excluded), averaged in float32. What cache-hidden stores and the rollout computes."""
    hidden = list(every.values())
    dtype = hidden[0].dtype
    return (torch.stack([h[row, image_tokens].float().mean(0) for h in hidden]).to(dtype),
            torch.stack([h[row, n_img:][visible].float().mean(0) for h in hidden]).to(dtype))


def open_prefix(checkpoint: Checkpoint | str, layer: int, prompt_format: str, device: str, precision: str,
                attention: str = "eager", norm_stats: str | None = None) -> Pi05Prefix:
    """The checkpoint loaded and wrapped as a Pi05Prefix with its tokenizer and prompt format (cache-hidden's and
    the rollout's one way in)."""
    from premover_data.backbones.prompts import prompts_for
    from premover_data.backbones.tokenizer import load_tokenizer

    checkpoint = resolve(checkpoint)
    policy = load_policy(checkpoint, device=device, precision=precision)
    tokenizer = load_tokenizer(checkpoint)
    return Pi05Prefix(policy, tokenizer, layer, prompts_for(prompt_format, checkpoint, tokenizer, norm_stats),
                      attention)
