"""`train-heads`: Premover's heads and readiness threshold trained on the hidden-state cache.

Samples are (frame, prefix) pairs of the cache index, their tensors read through safetensors memory maps one batch
at a time (never the whole cache in RAM), the target masks from the frames' `<view>_mask` columns (the cache's views,
in VIEWS order, as its image tokens are). Trains on one split, evaluates on another after every epoch.

The cache decides the heads: a v1 cache (one layer) trains model.py's PremoverHeads; a recipe v2 cache (every
layer's pooled inputs) trains heads/mixed.py's MixedHeads on the regions artifacts/regions.py builds from the frames
and the prefixes (`--prefixes`), one pass as the paper's (`--epochs 1`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from premover_data import __version__, parameters, paths
from premover_data.artifacts.frames import Frames
from premover_data.artifacts.heads import HEADS_FILE, save_heads
from premover_data.artifacts.hidden import HiddenCache, Samples
from premover_data.artifacts.prefixes import Prefixes
from premover_data.executors.devices import pick_device
from premover_data.executors.threads import DEFAULT_THREADS, torch_threads
from premover_data.heads.metrics import ReadinessCounts, iou, scored_batches
from premover_data.io import config_hash, sha256_file, write_json_atomic
from premover_data.paper import FOCUS_THRESHOLD
from premover_data.parameters import param
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage, run_stage


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = param(5, "Passes over the training split.", min=1)
    batch_size: int = param(32, "(frame, prefix) pairs per step.", min=1)
    lr: float = param(1e-4, "AdamW learning rate (the paper: 1e-4).")
    weight_decay: float = param(1e-4, "AdamW weight decay.")
    clip: float = param(1.0, "Gradient norm clip.")
    seed: int = parameters.seed()
    train_split: str = param("train", "The split trained on.")
    eval_split: str = param("calibration", "Evaluated after every epoch.")
    hidden: int = param(512, "The heads' hidden width.", min=1, flag="--hidden-width")
    embedding: int = param(256, "The shared image-language space's width.", min=1)
    device: str = parameters.device()
    threads: int = parameters.threads(DEFAULT_THREADS)

    def __post_init__(self):
        parameters.check(self)


@dataclass(frozen=True)
class TrainResult:
    out: Path
    train_samples: int
    eval_samples: int
    curves: list[dict]  # per epoch (0: untrained): train_loss and eval_* metrics

    @property
    def headline(self) -> str:
        last = self.curves[-1]
        return (f"{self.train_samples} training pairs, {len(self.curves) - 1} epochs; loss "
                f"{last.get('eval_loss') or float('nan'):.3f}, readiness accuracy "
                f"{last.get('eval_ready_accuracy') or float('nan'):.3f}; heads: {self.out / HEADS_FILE}")


def evaluate_split(model, samples: Samples, batch_size: int, device: str = "cpu") -> dict:
    """Loss, focus IoU (p >= FOCUS_THRESHOLD against the mask, where the heads' rule measures the focus map),
    readiness accuracy and F1."""
    import torch

    model.eval()
    losses, ious, counts = [], [], ReadinessCounts()
    with torch.no_grad():
        for scored in scored_batches(model, samples, batch_size, device):
            losses.append(scored.loss)
            counts.add(scored.ready, scored.labels)
            ious += [iou(pi >= FOCUS_THRESHOLD, mi) for pi, mi, yi in zip(scored.p, scored.masks, scored.applies) if yi]
    return {"loss": sum(losses) / max(counts.n, 1), "focus_iou": float(np.mean(ious)) if ious else None,
            "ready_accuracy": counts.accuracy, "ready_f1": counts.f1, "samples": counts.n}


def code_sha256() -> str:
    """The sha256 of the code this stage runs (its import closure, the files DVC hashes for it, code_deps.py): which
    code trained the heads, the same in any clone of the same code, and unchanged by a change elsewhere."""
    from premover_data.code_deps import dependency_paths, files_sha256

    return files_sha256(dependency_paths([__name__.removeprefix("premover_data.")]))


class TrainStage(Stage[TrainConfig]):
    """The cache and its frames in, the heads out: one job (a training run), under the same protocol as the
    sharded stages (a completion marker, so a re-run with the same inputs and parameters trains nothing;
    meta/info.json; meta/report.json with the curves)."""

    name = "train-heads"
    unit = "run"
    bar = False  # one job: its own bar counts the training samples

    def __init__(self, config: TrainConfig, out: Path, hidden_dir: Path, frames_dir: Path, progress=None,
                 prefixes_dir: Path | None = None):
        super().__init__(config, out)
        self.hidden_dir, self.frames_dir, self.samples_bar = Path(hidden_dir), Path(frames_dir), progress
        self.prefixes_dir = None if prefixes_dir is None else Path(prefixes_dir)

    def input_folders(self) -> list[Path]:
        return [self.hidden_dir, self.frames_dir, *([self.prefixes_dir] if self.prefixes_dir else [])]

    @cached_property
    def samples(self) -> tuple[HiddenCache, Samples, Samples]:
        """(cache, training samples, evaluation samples), read once (plan checks them, run_one trains on them);
        refuses an empty split in one line."""
        cache, frames = HiddenCache(self.hidden_dir), Frames(self.frames_dir)
        prefixes = None if self.prefixes_dir is None else Prefixes(self.prefixes_dir)
        return (cache, cache.nonempty_samples(self.config.train_split, frames, "train-heads trains on", prefixes),
                cache.nonempty_samples(self.config.eval_split, frames, "train-heads evaluates after every epoch",
                                       prefixes))

    def plan(self) -> Plan:
        self.samples  # noqa: B018 - read and checked before anything is written
        # the input folders' meta/info.json: each names every shard's fingerprint, so it stands for their bytes
        return Plan([self.job(0, {str(folder / paths.INFO): sha256_file(folder / paths.INFO)
                                  for folder in self.input_folders()})])

    def worker(self):
        return torch_threads(self.config.threads)

    def run_one(self, job: Job, state) -> ShardResult:
        cache, train_set, eval_set = self.samples
        curves = fit(cache, train_set, eval_set, self.out, self.config, self.samples_bar)
        files = [self.out / HEADS_FILE, self.out / "config.json", self.out / "metrics.json", self.out / CURVES]
        return self.result(job, len(train_set), files, curves=curves, train_samples=len(train_set),
                           eval_samples=len(eval_set))

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        stats = results[0].stats
        result = TrainResult(self.out, stats["train_samples"], stats["eval_samples"], stats["curves"])
        return self.conclude(results, run, headline=result.headline,
                             report={key: stats[key] for key in ("train_samples", "eval_samples", "curves")})


CURVES = "plots/curves.json"


def train(hidden_dir: Path, frames_dir: Path, out: Path, config: TrainConfig, progress=None,
          prefixes_dir: Path | None = None, force: bool = False) -> TrainResult:
    """Train the heads; write heads.safetensors, config.json, metrics.json and plots/curves.json under `out`.
    `progress(total)` makes the progress bar (a tqdm, or anything with `update(n)` and `close()`), counted in
    samples; it is called once the inputs are checked. A recipe v2 cache needs `prefixes_dir`, the prefixes it was
    built from."""
    report = run_stage(TrainStage(config, out, hidden_dir, frames_dir, progress, prefixes_dir), force=force)
    details = report.details
    return TrainResult(Path(out), details["train_samples"], details["eval_samples"], details["curves"])


def new_heads(cache: HiddenCache, train_set: Samples, config: TrainConfig):
    """(config, untrained heads) for the cache: PremoverHeads on a v1 cache, MixedHeads on a recipe v2 cache (its
    readiness class weights from the training split's ready fraction)."""
    if not cache.layers:
        from premover_data.heads.model import HeadsConfig, PremoverHeads

        heads_config = HeadsConfig(width=cache.width, hidden=config.hidden, embedding=config.embedding)
        return heads_config, PremoverHeads(heads_config)
    from premover_data.heads.mixed import MixedHeads, MixedHeadsConfig, clipped_ready_fraction

    heads_config = MixedHeadsConfig(width=cache.width, depth=int(cache.info.details["depth"]), layers=cache.layers,
                                    ready_fraction=clipped_ready_fraction([r["label"] for r in train_set.rows]),
                                    hidden=config.hidden, embedding=config.embedding)
    return heads_config, MixedHeads(heads_config)


def fit(cache, train_set: Samples, eval_set: Samples, out: Path, config: TrainConfig, progress) -> list[dict]:
    """The training run: heads.safetensors, config.json, metrics.json and the curves under `out`; the curves."""
    import torch

    from premover_data.heads.model import parameter_count

    torch.manual_seed(config.seed)
    heads_config, model = new_heads(cache, train_set, config)
    device = pick_device(config.device)
    model = model.to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    rng = np.random.default_rng(config.seed)
    bar = progress(len(train_set) * config.epochs) if progress is not None else None
    curves = [{"epoch": 0, "train_loss": None, **{f"eval_{k}": v for k, v in
                                                 evaluate_split(model, eval_set, config.batch_size, device).items()}}]
    for epoch in range(1, config.epochs + 1):
        model.train()
        total, seen = 0.0, 0
        for batch in train_set.batches(config.batch_size, rng.permutation(len(train_set)), device=device):
            p, r = model.score(batch, views=len(train_set.views))
            loss = model.objective(batch, p, r)["loss"]
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.clip)
            optimizer.step()
            total, seen = total + loss.item() * len(r), seen + len(r)
            if bar is not None:
                bar.update(len(r))
        metrics = evaluate_split(model, eval_set, config.batch_size, device)
        curves.append({"epoch": epoch, "train_loss": total / seen, **{f"eval_{k}": v for k, v in metrics.items()}})
    if bar is not None:
        bar.close()
    save_heads(model.cpu(), out / HEADS_FILE)
    identity = {"backbone": cache.info.details.get("backbone"), "precision": cache.info.details.get("precision"),
                "layer": cache.info.config["layer"], **({"layers": list(cache.layers)} if cache.layers else {}),
                "prompt_format": cache.info.config["prompt_format"], "cache_inputs": config_hash(cache.info.inputs)}
    write_json_atomic(out / "config.json", {"heads": asdict(heads_config), "train": asdict(config),
                                            "cache": identity, "code_sha256": code_sha256(),
                                            "version": __version__, "parameters": parameter_count(model)})
    final = {k: v for k, v in curves[-1].items() if k != "epoch"}
    write_json_atomic(out / "metrics.json", {"train_samples": len(train_set), "eval_split": config.eval_split,
                                             "untrained": {k: v for k, v in curves[0].items() if k.startswith("eval_")},
                                             **final})
    write_json_atomic(out / CURVES, curves)
    return curves
