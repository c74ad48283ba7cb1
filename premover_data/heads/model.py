"""Premover's heads (paper Section 3, Appendix A): focus map, readiness gate, training objective, inference API.

f_img and f_lang map the frozen backbone's image-patch and prefix-token hidden states into a shared space
(Linear(d, 512) -> GELU -> Linear(512, 256), L2-normalised). S_ij = <z_img_i, z_lang_j>; the focus map is
p_i = sigmoid(s * max_j S_ij) over the valid prefix tokens. The two views' maps are averaged for the readiness
score r = mean of the top-K of p minus the mean of p; the gate acts iff r >= tau, a learnable threshold.

L_focus is the class-balanced BCE of Eq. 4 (positives weighted N-/max(N+, 1)) over all patches of both views,
applied only where the prefix names the target; L_ready = BCE((r - tau) / T, y). At d = 2048 the heads have
2 x (2048*512 + 512 + 512*256 + 256) = 2,360,832 parameters, the paper's 2.36 M.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from premover_data.paper import PAPER_ALPHA, TOP_K
from premover_data.recipes import Recipe


@dataclass(frozen=True)
class HeadsConfig:
    width: int  # the backbone's hidden width d
    hidden: int = 512
    embedding: int = 256  # the shared image-language space
    scale: float = 6.0  # s
    top_k: int = TOP_K  # K
    temperature: float = 0.10  # T
    lambda_focus: float = 1.0
    lambda_ready: float = 1.0
    alpha: float = PAPER_ALPHA  # injection floor
    tau_init: float = 0.1

    def to_dict(self) -> dict:
        return asdict(self)


def projection(width: int, hidden: int, embedding: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, embedding))


class RunTimeAPI:
    """The inference API both recipes' heads (this one and heads/mixed.py's) give a pi05 policy at run time."""

    @torch.no_grad()
    def injection_weights(self, p: torch.Tensor) -> torch.Tensor:
        """w = alpha + (1 - alpha) p: the weights for the next step's image-token embeddings."""
        return self.config.alpha + (1.0 - self.config.alpha) * p

    @torch.no_grad()
    def ready(self, r: torch.Tensor) -> torch.Tensor:
        """The readiness decision: act iff r >= tau."""
        return r >= self.tau


class PremoverHeads(RunTimeAPI, nn.Module):
    recipe = Recipe.v1
    start_updates = 1  # the first paper's start: the first ready step

    def __init__(self, config: HeadsConfig):
        super().__init__()
        self.config = config
        self.f_img = projection(config.width, config.hidden, config.embedding)
        self.f_lang = projection(config.width, config.hidden, config.embedding)
        self.tau = nn.Parameter(torch.tensor(float(config.tau_init)))

    def focus(self, h_img: torch.Tensor, h_lang: torch.Tensor, lang_mask: torch.Tensor) -> torch.Tensor:
        """p: (B, patches) from h_img (B, patches, d), h_lang (B, L, d) and lang_mask (B, L) of valid tokens."""
        z_img = F.normalize(self.f_img(h_img.float()), dim=-1)
        z_lang = F.normalize(self.f_lang(h_lang.float()), dim=-1)
        sim = torch.einsum("bnk,blk->bnl", z_img, z_lang)
        sim = sim.masked_fill(~lang_mask[:, None, :], float("-inf"))
        return torch.sigmoid(self.config.scale * sim.max(dim=-1).values)

    def readiness(self, p: torch.Tensor, views: int = 2, top_k: int | None = None) -> torch.Tensor:
        """r: (B,) from p (B, views * patches): the views' maps averaged, top-K mean minus global mean (K: the
        trained one unless given, as a calibration sweep does)."""
        return readiness_score(p.reshape(p.shape[0], views, -1).mean(dim=1), top_k or self.config.top_k)

    def forward(self, h_img, h_lang, lang_mask, views: int = 2, top_k: int | None = None):
        p = self.focus(h_img, h_lang, lang_mask)
        return p, self.readiness(p, views, top_k)

    # --- the interface the training and evaluation loops share with heads.mixed.MixedHeads ------------------------

    def score(self, batch: dict, views: int = 2) -> tuple[torch.Tensor, torch.Tensor]:
        """(p, r) of a batch as artifacts.hidden.Samples makes it."""
        return self(batch["h_img"], batch["h_lang"], batch["lang_mask"], views=views)

    def focus_applies(self, batch: dict) -> torch.Tensor:
        """The pairs whose focus map is supervised and measured: those whose prefix names the target."""
        return batch["labels"].bool()

    def objective(self, batch: dict, p: torch.Tensor, r: torch.Tensor) -> dict:
        return self.loss(p, r, batch["masks"], batch["labels"])

    def loss(self, p: torch.Tensor, r: torch.Tensor, masks: torch.Tensor, labels: torch.Tensor) -> dict:
        """The objective: lambda_focus * L_focus (prefixes that name the target only) + lambda_ready * L_ready."""
        cfg = self.config
        y = labels.float()
        ready = F.binary_cross_entropy_with_logits((r - self.tau) / cfg.temperature, y)
        applies = labels.bool()
        focus = focus_loss(p[applies], masks[applies]) if applies.any() else p.sum() * 0.0
        return {"loss": cfg.lambda_focus * focus + cfg.lambda_ready * ready, "focus": focus, "ready": ready}


def readiness_score(p: torch.Tensor, top_k: int) -> torch.Tensor:
    """Eq. 5: mean of the top-K entries of each row of p minus the row's mean."""
    k = min(top_k, p.shape[-1])
    return p.topk(k, dim=-1).values.mean(dim=-1) - p.mean(dim=-1)


def focus_loss(p: torch.Tensor, masks: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Eq. 4 per sample, averaged: BCE weighted by beta = N-/max(N+, 1) on positives and 1 on negatives."""
    m = masks.float()
    positives = m.sum(dim=-1, keepdim=True)
    negatives = m.shape[-1] - positives
    beta = torch.where(m > 0, negatives / positives.clamp(min=1.0), torch.ones_like(m))
    bce = -(m * torch.log(p.clamp(eps, 1 - eps)) + (1 - m) * torch.log((1 - p).clamp(eps, 1 - eps)))
    return ((beta * bce).sum(dim=-1) / beta.sum(dim=-1)).mean()


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
