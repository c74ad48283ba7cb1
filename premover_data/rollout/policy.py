"""Premover's heads inside LeRobot pi05's own action forward (`PI05Policy.predict_action_chunk`), never a second
backbone pass:

- a forward hook on `language_model.layers[k]` keeps the layer-k hidden states of the prefix pass (the denoising
  steps run the action expert on the cached keys and values, so the hook fires once per forward);
- the heads turn them into the focus map p_t and readiness r_t, exactly as on the cache (image tokens of the
  checkpoint's views in VIEWS order, the instruction prefix's own tokens);
- the focus map of one forward reweights the image token embeddings of the next: `embed_prefix`'s output, per
  patch and view, times w = alpha + (1 - alpha) p (Eq. 5-6); alpha = 1 leaves LeRobot's forward untouched. The
  paper's readiness averages the two views' maps (App. B); the injection uses each view's own map.

Recipe v2's heads (heads/mixed.py) read every layer: a hook on each keeps its states, the stored layers' image and
prefix-token states feed the mixed focus map and every layer's mean image patch and mean visible prompt token (in the
backbone's dtype, as cache-hidden stores them) the readiness MLP.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path

import torch

from premover_data.backbones.checkpoint import Checkpoint, resolve
from premover_data.backbones.pi05 import Pi05Prefix, Tokens, pooled_inputs
from premover_data.errors import ArtifactError
from premover_data.schema import PATCHES


@dataclass(frozen=True)
class Step:
    actions: torch.Tensor  # (B, chunk, action dim), LeRobot's own (before its postprocessor)
    focus: torch.Tensor  # p_t: (B, views * patches), VIEWS order
    readiness: torch.Tensor  # r_t: (B,)
    ready: torch.Tensor  # r_t >= tau: (B,) bool


class PremoverPolicy:
    """A pi05 policy with trained heads on layer `prefix.layer`. `alpha`: the injection floor (1: off); `top_k`:
    the readiness score's K (None: the heads' trained one)."""

    def __init__(self, policy, heads, prefix: Pi05Prefix, alpha: float = 0.2, top_k: int | None = None):
        self.policy, self.heads, self.prefix, self.alpha = policy, heads, prefix, float(alpha)
        self.top_k = top_k or heads.config.top_k  # recipe v2's heads have no K (0)
        self.previous: torch.Tensor | None = None  # p of the last forward, reweighting the next
        self.named: torch.Tensor | None = None  # (B,) whether that forward's prefix had any instruction token

    def reset(self) -> None:
        self.previous = self.named = None

    def weights(self) -> torch.Tensor | None:
        """Per image token of the prefix, in its embedding order, the injection weight from the last focus map
        (None: no injection this step). Missing camera slots keep weight 1, and so does every image token after a
        forward whose prefix was empty: it names nothing, so it has no focus map."""
        if self.previous is None or self.alpha >= 1.0 or not bool(self.named.any()):
            return None
        w_views = self.alpha + (1.0 - self.alpha) * self.previous  # (B, views * patches), VIEWS order
        w_views = torch.where(self.named[:, None], w_views, torch.ones_like(w_views))
        order = self.prefix.embedding_order()
        w = torch.ones((w_views.shape[0], len(order) * PATCHES), device=w_views.device)
        positions = self.prefix.view_tokens(PATCHES)
        w[:, positions] = w_views
        return w

    @contextlib.contextmanager
    def hooks(self, captured: dict):
        """`captured["hidden"]`: the heads' layer's states (v1), or by layer every layer's (v2)."""
        model = self.policy.model
        layers = (range(len(self.prefix.lm.layers)) if self.heads.recipe.mixes_layers else [self.prefix.layer])
        w = self.weights()

        def grab(layer):
            def hook(_module, _inputs, output):
                captured.setdefault("hidden", {}).setdefault(layer, output[0] if isinstance(output, tuple) else output)
            return hook

        original = model.embed_prefix

        def embed_prefix(images, img_masks, tokens, masks):
            embs, pad, att = original(images, img_masks, tokens, masks)
            captured["embeddings"] = embs
            if w is not None:
                n = w.shape[1]
                embs = torch.cat([embs[:, :n] * w[..., None].to(embs.dtype), embs[:, n:]], dim=1)
            return embs, pad, att

        handles = [self.prefix.lm.layers[k].register_forward_hook(grab(k)) for k in layers]
        model.embed_prefix = embed_prefix
        try:
            yield
        finally:
            for handle in handles:
                handle.remove()
            del model.embed_prefix  # the class's method again

    @torch.inference_mode()
    def step(self, batch: dict, tokens: Tokens, noise: torch.Tensor | None = None) -> Step:
        """One LeRobot action forward on `batch` (images and state as LeRobot's policy takes them, `tokens` the
        prompt as `Pi05Prefix.tokenize` builds it), with the heads read off its prefix pass."""
        batch = {**batch, "observation.language.tokens": tokens.ids,
                 "observation.language.attention_mask": tokens.mask}
        captured: dict = {}
        with self.hooks(captured):
            actions = self.policy.predict_action_chunk(batch, noise=noise)
        every = captured["hidden"]
        n_img = len(self.prefix.embedding_order()) * PATCHES
        image_tokens = self.prefix.view_tokens(PATCHES)

        def states(hidden):
            h_lang = torch.zeros((hidden.shape[0], longest, hidden.shape[-1]), dtype=hidden.dtype,
                                 device=hidden.device)
            for i, (a, e) in enumerate(tokens.spans):
                h_lang[i, :e - a] = hidden[i, n_img + a:n_img + e]
            return hidden[:, image_tokens], h_lang

        longest = max(1, max(e - a for a, e in tokens.spans))
        lang_mask = torch.zeros((len(tokens.spans), longest), dtype=torch.bool, device=tokens.ids.device)
        for i, (a, e) in enumerate(tokens.spans):
            lang_mask[i, :e - a] = True
        if self.heads.recipe.mixes_layers:
            stored = [states(every[k]) for k in self.heads.config.layers]
            h_img, h_lang = torch.stack([s[0] for s in stored], 1), torch.stack([s[1] for s in stored], 1)
            layers = {k: every[k] for k in range(len(every))}  # in layer order, as the cache pools them
            pooled = [pooled_inputs(layers, i, image_tokens, n_img, tokens.mask[i]) for i in range(len(tokens.spans))]
            p = self.heads.focus(h_img, h_lang, lang_mask)
            r = self.heads.readiness(torch.stack([x[0] for x in pooled]), torch.stack([x[1] for x in pooled]))
        else:
            h_img, h_lang = states(every[self.prefix.layer])
            p, r = self.heads(h_img, h_lang, lang_mask, views=len(self.prefix.views), top_k=self.top_k)
        # a prefix with no instruction token yet names nothing: no focus, not ready
        empty = ~lang_mask.any(dim=1)
        p, r = p.masked_fill(empty[:, None], 0.0), r.masked_fill(empty, float("-inf"))
        self.previous, self.named = p, ~empty
        return Step(actions, p, r, self.heads.ready(r))


def heads_identity(heads_file: Path) -> dict:
    """What train-heads recorded about the cache the heads learnt from (config.json beside heads.safetensors)."""
    config = Path(heads_file).parent / "config.json"
    try:
        return json.loads(config.read_text())["cache"]
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise ArtifactError(f"{config}: no train-heads config beside the heads ({exc.__class__.__name__}); the "
                            f"heads' backbone, layer and prompt format cannot be checked") from None


def load_premover(heads_file: Path, checkpoint: Checkpoint | str, device: str, norm_stats: str | None = None):
    """(PremoverPolicy, action postprocessor): the checkpoint at the heads' layer and prompt format, in LeRobot's
    precision for the device, with the heads."""
    from premover_data.artifacts.heads import load_heads
    from premover_data.backbones.actions import action_postprocessor
    from premover_data.backbones.pi05 import default_precision, open_prefix

    checkpoint = resolve(checkpoint)
    identity = heads_identity(heads_file)
    prefix = open_prefix(checkpoint, identity["layer"], identity["prompt_format"], device, default_precision(device),
                         norm_stats=norm_stats)
    heads = load_heads(heads_file).to(device)
    return PremoverPolicy(prefix.policy, heads, prefix), action_postprocessor(checkpoint, norm_stats)
