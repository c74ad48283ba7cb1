"""`evaluate`: trained heads measured on a held-out split of the cache.

Focus map (prefixes that name the target): patch IoU at p >= 0.5, AUROC and precision at K against the target
mask. Readiness (all prefixes): accuracy and F1 of r >= tau. Commit point: per frame, the first of its prefixes
(shortest first) whose r >= tau, against the referent's emergence point. Streaming timeline (paper Appendix D):
one token every 12 simulator steps at about 13 Hz, so a prefix of n tokens arrives n * 12 / 13 s after typing
starts; the gate saves the time between its commit prefix and the full instruction.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from premover_data.io import write_json_atomic
from premover_data.schema import VIEWS
from premover_data.stages.heads import CacheSamples, ReadinessCounts, iou, load_heads

STEPS_PER_TOKEN = 12
POLICY_HZ = 13.0


@dataclass(frozen=True)
class EvaluateConfig:
    split: str = "evaluation"
    batch_size: int = 32
    top_k: int = 10  # precision at K
    figures: int = 4  # frames drawn in the qualitative figure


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
    return tokens * STEPS_PER_TOKEN / POLICY_HZ


@torch.no_grad()
def evaluate(heads_file: Path, hidden_dir: Path, frames_dir: Path, prefixes_dir: Path, out: Path,
             config: EvaluateConfig) -> dict:
    import pyarrow.dataset as ds

    model = load_heads(heads_file)
    samples = CacheSamples(hidden_dir, frames_dir, config.split)
    if not len(samples):
        raise ValueError(f"{hidden_dir}: no cached pairs in split {config.split!r}")
    prefixes = ds.dataset(Path(prefixes_dir) / "data", format="parquet").to_table(
        columns=["frame_key", "prefix_id", "prefix_words", "num_words", "emergence"]).to_pylist()
    words = {(p["frame_key"], p["prefix_id"]): p for p in prefixes}
    ious, aurocs, precisions, per_frame = [], [], [], defaultdict(list)
    counts, maps = ReadinessCounts(), {}
    for start in range(0, len(samples), config.batch_size):
        picks = list(range(start, min(start + config.batch_size, len(samples))))
        batch = samples.batch(picks)
        p, r = model(batch["h_img"], batch["h_lang"], batch["lang_mask"], views=len(VIEWS))
        decision, y = model.ready(r).numpy(), batch["labels"].numpy()
        counts.add(decision, y)
        for i, row in enumerate(samples.rows[j] for j in picks):
            pi, mi = p[i].numpy(), batch["masks"][i].numpy().astype(bool)
            if y[i]:
                ious.append(iou(pi >= 0.5, mi))
                precisions.append(precision_at_k(pi, mi, config.top_k))
                if (score := auroc(pi, mi)) is not None:
                    aurocs.append(score)
                maps.setdefault(row["frame_key"], pi)
            info = words[(row["frame_key"], row["prefix_id"])]
            per_frame[row["frame_key"]].append((info["prefix_words"], bool(decision[i]), row["token_end"] -
                                                row["token_start"], info["num_words"], info["emergence"]))
    commits, saved = [], []
    for rows in per_frame.values():
        rows.sort()
        full_tokens = rows[-1][2]
        committed = next((r for r in rows if r[1]), None)
        emergence = rows[0][4]
        commits.append(None if committed is None else committed[0] - emergence)
        saved.append(0.0 if committed is None else seconds_for(full_tokens - committed[2]))
    early = [c for c in commits if c is not None]
    n = len(samples)
    metrics = {
        "split": config.split, "pairs": n, "frames": len(per_frame),
        "focus_iou": _mean(ious), "focus_auroc": _mean(aurocs), f"focus_precision_at_{config.top_k}": _mean(precisions),
        "ready_accuracy": counts.accuracy, "ready_f1": counts.f1,
        "commit_minus_emergence_words": _mean(early),
        "commit_before_referent_fraction": float(np.mean([c < 0 for c in early])) if early else None,
        "never_committed_fraction": float(np.mean([c is None for c in commits])),
        "seconds_saved_per_frame": _mean(saved), "seconds_per_token": round(seconds_for(1), 4),
        "config": asdict(config)}
    out = Path(out)
    write_json_atomic(out / "metrics.json", metrics)
    if maps:
        from premover_data.show import focus_grid

        focus_grid(frames_dir, maps, out / "focus.png", config.figures)
    return metrics


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None
