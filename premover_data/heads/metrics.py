"""How trained heads are judged: focus-map overlap and ranking against the target masks, readiness decisions
against labels, and the streaming clock that turns tokens into seconds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from premover_data.paper import POLICY_HZ, STEPS_PER_TOKEN


def iou(pred: np.ndarray, truth: np.ndarray) -> float:
    union = np.logical_or(pred, truth).sum()
    return float(np.logical_and(pred, truth).sum() / union) if union else 1.0


@dataclass
class ReadinessCounts:
    """Readiness decisions against labels, accumulated over batches."""

    correct: int = 0
    tp: int = 0
    fp: int = 0
    fn: int = 0
    n: int = 0

    def add(self, decision: np.ndarray, y: np.ndarray) -> None:
        self.correct += int((decision == y).sum())
        self.tp += int((decision & y).sum())
        self.fp += int((decision & ~y).sum())
        self.fn += int((~decision & y).sum())
        self.n += len(y)

    @property
    def accuracy(self) -> float:
        return self.correct / max(self.n, 1)

    @property
    def f1(self) -> float:
        return 2 * self.tp / max(2 * self.tp + self.fp + self.fn, 1)


def auroc(scores: np.ndarray, truth: np.ndarray) -> float | None:
    """Area under the ROC curve by the rank-sum (Mann-Whitney) formula, ties averaged; None with one class."""
    truth = truth.astype(bool)
    positives, negatives = truth.sum(), (~truth).sum()
    if positives == 0 or negatives == 0:
        return None
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    i = 0
    while i < len(scores):
        j = i
        while j + 1 < len(scores) and sorted_scores[j + 1] == sorted_scores[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return float((ranks[truth].sum() - positives * (positives + 1) / 2.0) / (positives * negatives))


def precision_at_k(scores: np.ndarray, truth: np.ndarray, k: int) -> float:
    top = np.argsort(-scores, kind="mergesort")[:k]
    return float(truth[top].mean())


def seconds_for(tokens: int) -> float:
    """Seconds the streaming clock takes to reveal `tokens` tokens."""
    return tokens * STEPS_PER_TOKEN / POLICY_HZ


def mean_or_none(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


@dataclass(frozen=True)
class Scored:
    """One batch of pairs through the heads: numpy arrays, in the samples' order from `start`."""

    start: int  # the batch's first pair, an index into `samples.rows`
    p: np.ndarray  # (B, patches) focus map
    r: np.ndarray  # (B,) readiness score
    ready: np.ndarray  # (B,) r >= tau
    masks: np.ndarray  # (B, patches) the focus map's targets, as the samples read them
    applies: np.ndarray  # (B,) the pairs whose focus map is measured (the heads' rule)
    labels: np.ndarray  # (B,) readiness labels
    loss: float  # the batch's summed loss (mean loss x B)


def scored_batches(model, samples, batch_size: int, device: str = "cpu"):
    """The one evaluation loop (train-heads after every epoch, evaluate on its split): every batch of `samples`
    through `model` (either recipe's heads), in order. Call under torch.no_grad()."""
    start = 0
    for batch in samples.batches(batch_size, device=device):
        p, r = model.score(batch, views=len(samples.views))
        loss = float(model.objective(batch, p, r)["loss"]) * len(r)
        yield Scored(start, p.cpu().numpy(), r.cpu().numpy(), model.ready(r).cpu().numpy(),
                     batch["masks"].cpu().numpy(), model.focus_applies(batch).cpu().numpy(),
                     batch["labels"].cpu().numpy(), loss)
        start += len(r)
