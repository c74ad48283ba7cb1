"""`train-heads`: Premover's heads and readiness threshold trained on the hidden-state cache.

Samples are (frame, prefix) pairs of the cache index; their tensors are read through safetensors memory maps one
batch at a time (never the whole cache in RAM), the target masks from the frames' `<view>_mask` columns (both views,
in VIEWS order, as the cache's image tokens are). Trains on one split, evaluates on another after every epoch.
"""

from __future__ import annotations

import json
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from premover_data import __version__, layout
from premover_data.focus import HeadsConfig, PremoverHeads
from premover_data.io import atomic_path, canonical_json, config_hash, write_json_atomic
from premover_data.schema import VIEWS


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 5
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 1e-4
    clip: float = 1.0
    seed: int = 0
    train_split: str = "train"
    eval_split: str = "calibration"
    hidden: int = 512
    out: int = 256


class CacheSamples:
    """The (frame, prefix) pairs of one split, read from the cache through memory maps."""

    def __init__(self, hidden_dir: Path, frames_dir: Path, split: str):
        import pyarrow.dataset as ds
        import pyarrow.parquet as pq

        self.hidden_dir = Path(hidden_dir)
        info = json.loads((self.hidden_dir / layout.INFO).read_text())
        self.info = info
        index = ds.dataset(self.hidden_dir / "index", format="parquet").to_table()
        self.rows = [r for r in index.to_pylist() if r["split"] == split]
        keys = {r["frame_key"] for r in self.rows}
        self.masks = {}
        for shard in layout.shard_files(frames_dir):
            table = pq.read_table(shard, columns=["frame_key", *[f"{v}_mask" for v in VIEWS]])
            for row in table.to_pylist():
                if row["frame_key"] in keys:
                    self.masks[row["frame_key"]] = np.concatenate([row[f"{v}_mask"] for v in VIEWS])
        self._files: dict = {}
        self.width = int(info["width"])

    def __len__(self) -> int:
        return len(self.rows)

    def _file(self, shard: int):
        from safetensors import safe_open

        if shard not in self._files:
            self._files[shard] = safe_open(str(layout.tensors_path(self.hidden_dir, shard)), framework="pt")
        return self._files[shard]

    def batch(self, picks) -> dict[str, torch.Tensor]:
        rows = [self.rows[i] for i in picks]
        images, langs = [], []
        for r in rows:
            f = self._file(r["shard"])
            images.append(f.get_slice("image")[r["row"]])
            langs.append(f.get_slice("lang")[r["lang_offset"]:r["lang_offset"] + r["lang_len"]])
        longest = max(1, max(len(x) for x in langs))
        lang = torch.zeros((len(rows), longest, self.width), dtype=images[0].dtype)
        lang_mask = torch.zeros((len(rows), longest), dtype=torch.bool)
        for i, x in enumerate(langs):
            lang[i, :len(x)] = x
            lang_mask[i, :len(x)] = True
        return {"h_img": torch.stack(images), "h_lang": lang, "lang_mask": lang_mask,
                "masks": torch.as_tensor(np.stack([self.masks[r["frame_key"]] for r in rows])),
                "labels": torch.tensor([r["label"] for r in rows])}

    def batches(self, batch_size: int, order=None):
        order = np.arange(len(self)) if order is None else order
        for start in range(0, len(order), batch_size):
            yield self.batch(order[start:start + batch_size])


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


@torch.no_grad()
def evaluate_split(model: PremoverHeads, samples: CacheSamples, batch_size: int) -> dict:
    """Loss, focus IoU (p >= 0.5 against the mask, prefixes that name the target), readiness accuracy and F1."""
    model.eval()
    losses, ious, counts = [], [], ReadinessCounts()
    for batch in samples.batches(batch_size):
        p, r = model(batch["h_img"], batch["h_lang"], batch["lang_mask"], views=len(VIEWS))
        losses.append(float(model.loss(p, r, batch["masks"], batch["labels"])["loss"]) * len(r))
        y = batch["labels"].numpy()
        counts.add(model.ready(r).numpy(), y)
        for pi, mi, yi in zip(p.numpy(), batch["masks"].numpy(), y):
            if yi:
                ious.append(iou(pi >= 0.5, mi))
    return {"loss": sum(losses) / max(counts.n, 1), "focus_iou": float(np.mean(ious)) if ious else None,
            "ready_accuracy": counts.accuracy, "ready_f1": counts.f1, "samples": counts.n}


def code_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).parent).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def train(hidden_dir: Path, frames_dir: Path, out: Path, config: TrainConfig, progress=None) -> dict:
    """Train the heads; write heads.safetensors, config.json, metrics.json and plots/curves.json under `out`."""
    from safetensors.torch import save_file

    torch.manual_seed(config.seed)
    train_set = CacheSamples(hidden_dir, frames_dir, config.train_split)
    eval_set = CacheSamples(hidden_dir, frames_dir, config.eval_split)
    if not len(train_set):
        raise ValueError(f"{hidden_dir}: no cached pairs in split {config.train_split!r}")
    heads_config = HeadsConfig(width=train_set.width, hidden=config.hidden, out=config.out)
    model = PremoverHeads(heads_config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    curves = [{"epoch": 0, "train_loss": None, **{f"eval_{k}": v for k, v in
                                                 evaluate_split(model, eval_set, config.batch_size).items()}}]
    for epoch in range(1, config.epochs + 1):
        model.train()
        total, seen = 0.0, 0
        for batch in train_set.batches(config.batch_size, rng.permutation(len(train_set))):
            p, r = model(batch["h_img"], batch["h_lang"], batch["lang_mask"], views=len(VIEWS))
            loss = model.loss(p, r, batch["masks"], batch["labels"])["loss"]
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.clip)
            optimizer.step()
            total, seen = total + loss.item() * len(r), seen + len(r)
            if progress:
                progress(len(r))
        metrics = evaluate_split(model, eval_set, config.batch_size) if len(eval_set) else {}
        curves.append({"epoch": epoch, "train_loss": total / seen, **{f"eval_{k}": v for k, v in metrics.items()}})
    out = Path(out)
    with atomic_path(out / "heads.safetensors") as tmp:
        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(tmp),
                  metadata={"premover": canonical_json({"heads": heads_config.to_dict()})})
    identity = {"backbone": train_set.info.get("backbone"), "layer": train_set.info["config"]["layer"],
                "prompt_format": train_set.info["config"]["prompt_format"],
                "cache_inputs": config_hash(train_set.info["inputs"])}
    write_json_atomic(out / "config.json", {"heads": heads_config.to_dict(), "train": asdict(config),
                                            "cache": identity, "code_revision": code_revision(),
                                            "version": __version__, "parameters": sum(
                                                p.numel() for p in model.parameters())})
    final = {k: v for k, v in curves[-1].items() if k != "epoch"}
    write_json_atomic(out / "metrics.json", {"train_samples": len(train_set), "eval_split": config.eval_split,
                                             "untrained": {k: v for k, v in curves[0].items() if k.startswith("eval_")},
                                             **final})
    write_json_atomic(out / "plots" / "curves.json", curves)
    return {"train_samples": len(train_set), "eval_samples": len(eval_set), "curves": curves}


def load_heads(path: Path) -> PremoverHeads:
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as f:
        heads_config = HeadsConfig(**json.loads(f.metadata()["premover"])["heads"])
    model = PremoverHeads(heads_config)
    model.load_state_dict(load_file(str(path)))
    return model.eval()
