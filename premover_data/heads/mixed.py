"""Recipe v2's heads (arXiv 2605.12160, Sections 3.1-3.2, Appendix A.1-A.3): a learned mix of the backbone's layers,
the focus map of model.py on the mixed states, a readiness MLP on pooled features and a learned threshold, and the
three losses (focus, region-contrastive, readiness) at unit weights.

- Layer mix: logits gamma_b for every layer b of the backbone, omega = softmax(gamma), shared by image and language.
  The focus map mixes the layers whose patch and token states the cache stores (`layers`, every layer by default)
  by omega restricted to them and renormalised: with every layer stored it is omega itself (the paper's).
- Focus map: f_img, f_lang as model.py's (two-layer GELU MLPs, hidden 512, output 256, l2-normalised), scale 6.
- Readiness: the omega-mixed mean image patch and mean visible prompt token (the cache's pooled inputs), each
  l2-normalised, concatenated, through Linear(2d, 256) -> GELU -> Linear(256, 1) with the last layer zero-initialised,
  so r = sigmoid(.) starts at 0.5; ready iff r >= tau, tau learned from 0.1.
- Losses: L_focus, Eq. 4's class-balanced BCE, on every pair (an all-zero supervision mask is kept); L_contrast, for
  each negative region n with weight eta_n, softplus(scale * (mean p over n - mean p over the positive region)),
  averaged with the weights eta (zero where the regions are empty); L_ready, BCE((r - tau) / T, y) weighted
  1 / (2 rho) on ready and 1 / (2 (1 - rho)) on not-ready pairs, rho the training split's ready fraction clipped to
  [V2_READY_FRACTION_CLIP, 1 - V2_READY_FRACTION_CLIP]. The paper names these losses and their weights but not their
  formulas: the contrast's form and T (model.py's 0.1) are ours.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from premover_data.heads.model import RunTimeAPI, focus_loss, projection
from premover_data.paper import PAPER_ALPHA, V2_READY_FRACTION_CLIP, V2_READY_HIDDEN, V2_START_UPDATES, V2_TAU_INIT
from premover_data.recipes import Recipe


@dataclass(frozen=True)
class MixedHeadsConfig:
    width: int  # the backbone's hidden width d
    depth: int  # its layers B: one mix logit each
    layers: tuple[int, ...]  # the layers whose patch and token states the cache holds, ascending
    ready_fraction: float = 0.5  # rho of the training split, clipped (fit sets it)
    hidden: int = 512
    embedding: int = 256
    scale: float = 6.0
    ready_hidden: int = V2_READY_HIDDEN
    temperature: float = 0.10
    tau_init: float = V2_TAU_INIT
    alpha: float = PAPER_ALPHA  # injection floor
    top_k: int = 0  # none: readiness is the MLP's, not a top-K score (what the rollout records as K)

    def __post_init__(self):
        object.__setattr__(self, "layers", tuple(int(k) for k in self.layers))

    def to_dict(self) -> dict:
        return asdict(self)


def clipped_ready_fraction(labels) -> float:
    """rho: the fraction of ready labels, clipped away from 0 and 1."""
    rho = float(torch.as_tensor(labels, dtype=torch.float32).mean()) if len(labels) else 0.5
    return min(max(rho, V2_READY_FRACTION_CLIP), 1.0 - V2_READY_FRACTION_CLIP)


class MixedHeads(RunTimeAPI, nn.Module):
    recipe = Recipe.v2
    start_updates = V2_START_UPDATES  # the revision's start: ready at two consecutive prefix updates

    def __init__(self, config: MixedHeadsConfig):
        super().__init__()
        self.config = config
        self.gamma = nn.Parameter(torch.zeros(config.depth))  # a uniform mix at the start
        self.f_img = projection(config.width, config.hidden, config.embedding)
        self.f_lang = projection(config.width, config.hidden, config.embedding)
        self.ready_mlp = nn.Sequential(nn.Linear(2 * config.width, config.ready_hidden), nn.GELU(),
                                       nn.Linear(config.ready_hidden, 1))
        nn.init.zeros_(self.ready_mlp[-1].weight)
        nn.init.zeros_(self.ready_mlp[-1].bias)
        self.tau = nn.Parameter(torch.tensor(float(config.tau_init)))

    def mix(self) -> torch.Tensor:
        """omega: (depth,) the layers' weights."""
        return torch.softmax(self.gamma, dim=0)

    def stored_mix(self) -> torch.Tensor:
        """omega over the stored layers, renormalised: (len(layers),)."""
        return torch.softmax(self.gamma[list(self.config.layers)], dim=0)

    def focus(self, h_img: torch.Tensor, h_lang: torch.Tensor, lang_mask: torch.Tensor) -> torch.Tensor:
        """p: (B, patches) from h_img (B, layers, patches, d), h_lang (B, layers, L, d) of the stored layers and
        lang_mask (B, L)."""
        w = self.stored_mix()
        z_img = F.normalize(self.f_img(torch.einsum("s,bsnd->bnd", w, h_img.float())), dim=-1)
        z_lang = F.normalize(self.f_lang(torch.einsum("s,bsld->bld", w, h_lang.float())), dim=-1)
        sim = torch.einsum("bnk,blk->bnl", z_img, z_lang).masked_fill(~lang_mask[:, None, :], float("-inf"))
        return torch.sigmoid(self.config.scale * sim.max(dim=-1).values)

    def readiness(self, pooled_img: torch.Tensor, pooled_lang: torch.Tensor) -> torch.Tensor:
        """r: (B,) from the pooled inputs of every layer, each (B, depth, d)."""
        w = self.mix()
        features = torch.cat([F.normalize(torch.einsum("l,bld->bd", w, pooled.float()), dim=-1)
                              for pooled in (pooled_img, pooled_lang)], dim=-1)
        return torch.sigmoid(self.ready_mlp(features).squeeze(-1))

    def score(self, batch: dict, views: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
        """(p, r) of a batch as artifacts.hidden.RegionSamples makes it."""
        p = self.focus(batch["h_img"], batch["h_lang"], batch["lang_mask"])
        return p, self.readiness(batch["pooled_img"], batch["pooled_lang"])

    def focus_applies(self, batch: dict) -> torch.Tensor:
        """The pairs whose focus map is measured: a nonempty supervision mask."""
        return batch["masks"].bool().any(dim=-1)

    def objective(self, batch: dict, p: torch.Tensor, r: torch.Tensor) -> dict:
        cfg = self.config
        y = batch["labels"].float()
        weights = torch.where(y > 0, 0.5 / cfg.ready_fraction, 0.5 / (1.0 - cfg.ready_fraction))
        ready = (weights * F.binary_cross_entropy_with_logits((r - self.tau) / cfg.temperature, y,
                                                              reduction="none")).mean()
        focus = focus_loss(p, batch["masks"])
        contrast = contrastive_loss(p, batch["positive"], batch["negatives"], batch["negative_weights"], cfg.scale)
        return {"loss": focus + contrast + ready, "focus": focus, "contrast": contrast, "ready": ready}


def region_means(p: torch.Tensor, regions: torch.Tensor) -> torch.Tensor:
    """The mean of p over each region: p (B, P), regions (B, N, P) bool -> (B, N) (0 for an empty region)."""
    r = regions.float()
    return torch.einsum("bp,bnp->bn", p, r) / r.sum(dim=-1).clamp(min=1.0)


def contrastive_loss(p: torch.Tensor, positive: torch.Tensor, negatives: torch.Tensor, weights: torch.Tensor,
                     scale: float) -> torch.Tensor:
    """L_contrast over a batch: per pair the eta-weighted mean over its negative regions of
    softplus(scale * (mean p over the negative - mean p over the positive)); 0 for a pair without a positive
    region or a negative one (`weights` 0 pads the negatives); the batch's mean."""
    has = positive.any(dim=-1) & (weights > 0).any(dim=-1)
    if not has.any():
        return p.sum() * 0.0
    pos = region_means(p, positive[:, None, :])  # (B, 1)
    gaps = F.softplus(scale * (region_means(p, negatives) - pos))
    per_pair = (weights * gaps).sum(dim=-1) / weights.sum(dim=-1).clamp(min=1e-12)
    return torch.where(has, per_pair, torch.zeros_like(per_pair)).mean()
