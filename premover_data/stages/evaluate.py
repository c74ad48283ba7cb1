"""`evaluate`: trained heads measured on a held-out split of the cache.

Focus map (prefixes that name the target): patch IoU at p >= 0.5, AUROC and precision at K against the target
mask. Readiness (all prefixes): accuracy and F1 of r >= tau. Commit point: per frame, the first of its prefixes
(shortest first) whose r >= tau, against the referent's emergence point; over all frames, and over the first frame of
each episode alone (the idle initial scene, what the gate sees at deployment). Streaming timeline (paper Appendix D):
one token every 12 simulator steps at about 13 Hz, so a prefix of n tokens arrives n * 12 / 13 s after typing
starts; the gate saves the time between its commit prefix and the full instruction.

Recipe v2's heads (heads/mixed.py) are measured the same way against their supervision masks (where nonempty), and
by the revision's Figure 5 (`cutoff.json`, `plots/cutoff.png`): the mean readiness score, the ready fraction and
the focus gap (the mean of the map's top 16 patches minus the mean of the rest) by the prefix's word position
relative to the readiness cutoff (its word count minus the cutoff's).
"""

from __future__ import annotations

import contextlib
from collections import defaultdict
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from premover_data import parameters, paths
from premover_data.artifacts.frames import Frames
from premover_data.artifacts.heads import load_heads
from premover_data.artifacts.hidden import HiddenCache
from premover_data.artifacts.prefixes import Prefixes
from premover_data.executors.devices import pick_device
from premover_data.executors.threads import DEFAULT_THREADS, torch_threads
from premover_data.heads.metrics import (ReadinessCounts, auroc, iou, mean_or_none, precision_at_k, scored_batches,
                                         seconds_for)
from premover_data.io import sha256_file, write_json_atomic
from premover_data.paper import FOCUS_THRESHOLD, TOP_K, V2_FOCUS_GAP_TOP
from premover_data.parameters import param
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage, run_stage


@dataclass(frozen=True)
class EvaluateConfig:
    split: str = param("evaluation", "evaluation or calibration.")
    batch_size: int = param(32, "(frame, prefix) pairs per forward.", min=1)
    top_k: int = param(TOP_K, "K of precision at K.", min=1)
    figures: int = param(4, "Frames drawn in OUT/focus.png.", min=0)
    device: str = parameters.device()
    threads: int = parameters.threads(DEFAULT_THREADS)

    def __post_init__(self):
        parameters.check(self)


@dataclass(frozen=True)
class EvalMetrics:
    """metrics.json, field for field."""

    split: str
    pairs: int
    frames: int
    focus_iou: float | None
    focus_auroc: float | None
    focus_precision_at_k: float | None
    ready_accuracy: float
    ready_f1: float
    readiness: str  # the rule the prefixes' labels follow (identified | named)
    # commit: the shortest prefix the gate accepts, against the word where the target is named (emergence) and
    # where it is identified among its look-alikes, whichever rule trained the heads
    commit_minus_emergence_words: float | None
    commit_before_referent_fraction: float | None
    commit_minus_identified_words: float | None
    commit_before_identified_fraction: float | None
    never_committed_fraction: float
    seconds_saved_per_frame: float | None
    # the first frame of each episode: the idle initial scene the gate sees at deployment
    episodes: int
    first_frame_commit_minus_emergence_words: float | None
    first_frame_commit_minus_identified_words: float | None
    first_frame_commit_before_identified_fraction: float | None  # of the episodes: the gate's wrong-object risk
    first_frame_never_committed_fraction: float | None
    first_frame_seconds_saved: float | None
    seconds_per_token: float
    config: dict

    @property
    def headline(self) -> str:
        def fmt(value):
            return "n/a" if value is None else f"{value:.3f}"

        return (f"{self.pairs} pairs ({self.split}): focus IoU {fmt(self.focus_iou)}, AUROC {fmt(self.focus_auroc)}, "
                f"readiness accuracy {fmt(self.ready_accuracy)}, F1 {fmt(self.ready_f1)}, "
                f"{fmt(self.seconds_saved_per_frame)} s saved per frame, {fmt(self.first_frame_seconds_saved)} s on "
                f"episodes' first frames")


class EvaluateStage(Stage[EvaluateConfig]):
    """Heads, cache, frames and prefixes in, metrics.json and focus.png out: one job, under the stage protocol (a
    completion marker: a re-run with the same inputs and parameters measures nothing again; meta/info.json)."""

    name = "evaluate"
    unit = "run"
    bar = False  # one job

    def __init__(self, config: EvaluateConfig, out: Path, heads_file: Path, hidden_dir: Path, frames_dir: Path,
                 prefixes_dir: Path):
        super().__init__(config, out)
        self.heads_file = Path(heads_file)
        self.hidden_dir, self.frames_dir, self.prefixes_dir = Path(hidden_dir), Path(frames_dir), Path(prefixes_dir)

    def input_folders(self) -> list[Path]:
        return [self.hidden_dir, self.frames_dir, self.prefixes_dir]

    @cached_property
    def inputs(self):
        """(heads, frames, samples of the split), read once (plan checks them, run_one measures them); a missing or
        unreadable heads file, or an empty split, is one line."""
        heads, frames = load_heads(self.heads_file), Frames(self.frames_dir)
        return heads, frames, HiddenCache(self.hidden_dir).nonempty_samples(self.config.split, frames,
                                                                            "evaluate measures",
                                                                            Prefixes(self.prefixes_dir))

    def plan(self) -> Plan:
        self.inputs  # noqa: B018 - read and checked before anything is written
        # the heads' bytes, and the input folders' meta/info.json (each names its shards' fingerprints)
        infos = [folder / paths.INFO for folder in self.input_folders()]
        return Plan([self.job(0, {str(f): sha256_file(f) for f in (self.heads_file, *infos)})])

    @contextlib.contextmanager
    def worker(self):
        import torch

        with torch.no_grad(), torch_threads(self.config.threads):
            yield None

    def run_one(self, job: Job, state) -> ShardResult:
        heads = self.inputs[0]
        metrics, drew = measure(*self.inputs, Prefixes(self.prefixes_dir), self.out, self.config)
        files = [self.out / "metrics.json", *([self.out / "focus.png"] if drew else []),
                 *([self.out / CUTOFF, self.out / CUTOFF_PLOT] if heads.recipe.mixes_layers else [])]
        return self.result(job, metrics.pairs, files, metrics=asdict(metrics))

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        metrics = EvalMetrics(**results[0].stats["metrics"])
        return self.conclude(results, run, headline=metrics.headline, report={"metrics": asdict(metrics)})


def evaluate(heads_file: Path, hidden_dir: Path, frames_dir: Path, prefixes_dir: Path, out: Path,
             config: EvaluateConfig, force: bool = False) -> EvalMetrics:
    report = run_stage(EvaluateStage(config, out, heads_file, hidden_dir, frames_dir, prefixes_dir), force=force)
    return EvalMetrics(**report.details["metrics"])


def measure(heads, frames: Frames, samples, prefixes: Prefixes, out: Path,
            config: EvaluateConfig) -> tuple[EvalMetrics, bool]:
    """The metrics of the heads on `samples`, written to out/metrics.json, and out/focus.png when a prefix named
    its target (whether it was drawn)."""
    device = pick_device(config.device)
    model = heads.to(device)
    prefixes = prefixes.table(
        columns=["frame_key", "prefix_id", "prefix_words", "num_words", "emergence", "identified", "readiness",
                 "episode", "frame_index"]).to_pylist()
    words = {(p["frame_key"], p["prefix_id"]): p for p in prefixes}
    ious, aurocs, precisions, per_frame, by_position = [], [], [], defaultdict(list), defaultdict(list)
    counts, maps = ReadinessCounts(), {}
    for scored in scored_batches(model, samples, config.batch_size, device):
        p, decision, y, masks = scored.p, scored.ready, scored.labels, scored.masks.astype(bool)
        counts.add(decision, y)
        rows = samples.rows[scored.start:scored.start + len(y)]
        for i, row in enumerate(rows):
            pi, mi = p[i], masks[i]
            info = words[(row["frame_key"], row["prefix_id"])]
            if model.recipe.mixes_layers:  # Figure 5's inputs: only v2's heads draw it
                by_position[info["prefix_words"] - cutoff_words(info)].append(
                    (float(scored.r[i]), bool(decision[i]), focus_gap(pi, len(samples.views))))
            if scored.applies[i]:
                ious.append(iou(pi >= FOCUS_THRESHOLD, mi))
                precisions.append(precision_at_k(pi, mi, config.top_k))
                if (score := auroc(pi, mi)) is not None:
                    aurocs.append(score)
                maps.setdefault(row["frame_key"], pi)
            per_frame[row["frame_key"]].append((info["prefix_words"], bool(decision[i]), row["token_end"] -
                                                row["token_start"], info["emergence"], info["identified"]))
    commit, commit_identified, saved = {}, {}, {}
    for key, rows in per_frame.items():
        rows.sort()
        full_tokens = rows[-1][2]
        committed = next((r for r in rows if r[1]), None)
        commit[key] = None if committed is None else committed[0] - rows[0][3]
        commit_identified[key] = None if committed is None else committed[0] - rows[0][4]
        saved[key] = 0.0 if committed is None else seconds_for(full_tokens - committed[2])
    first = {}
    for p in prefixes:
        if p["frame_key"] in per_frame and p["frame_index"] < first.get(p["episode"], (np.inf, None))[0]:
            first[p["episode"]] = (p["frame_index"], p["frame_key"])
    firsts = [key for _, key in first.values()]
    early = [c for c in commit.values() if c is not None]
    early_identified = [c for c in commit_identified.values() if c is not None]
    rules = sorted({p["readiness"] for p in prefixes})
    n = len(samples)
    metrics = EvalMetrics(
        split=config.split, pairs=n, frames=len(per_frame), focus_iou=mean_or_none(ious),
        focus_auroc=mean_or_none(aurocs), focus_precision_at_k=mean_or_none(precisions),
        ready_accuracy=counts.accuracy, ready_f1=counts.f1, readiness=",".join(rules),
        commit_minus_emergence_words=mean_or_none(early),
        commit_before_referent_fraction=float(np.mean([c < 0 for c in early])) if early else None,
        commit_minus_identified_words=mean_or_none(early_identified),
        commit_before_identified_fraction=float(np.mean([c < 0 for c in early_identified])) if early_identified
        else None,
        never_committed_fraction=float(np.mean([c is None for c in commit.values()])),
        seconds_saved_per_frame=mean_or_none(list(saved.values())), episodes=len(firsts),
        first_frame_commit_minus_emergence_words=mean_or_none([commit[k] for k in firsts if commit[k] is not None]),
        first_frame_commit_minus_identified_words=mean_or_none([commit_identified[k] for k in firsts
                                                                if commit_identified[k] is not None]),
        first_frame_commit_before_identified_fraction=float(np.mean([
            commit_identified[k] is not None and commit_identified[k] < 0 for k in firsts])) if firsts else None,
        first_frame_never_committed_fraction=float(np.mean([commit[k] is None for k in firsts])) if firsts else None,
        first_frame_seconds_saved=mean_or_none([saved[k] for k in firsts]),
        seconds_per_token=round(seconds_for(1), 4), config=asdict(config))
    write_json_atomic(out / "metrics.json", asdict(metrics))
    if model.recipe.mixes_layers:
        curve = cutoff_curve(by_position)
        write_json_atomic(out / CUTOFF, curve)
        cutoff_plot(curve, out / CUTOFF_PLOT)
    if maps:
        from premover_data.show import focus_grid

        focus_grid(frames, maps, out / "focus.png", config.figures, views=samples.views)
    return metrics, bool(maps)


CUTOFF, CUTOFF_PLOT = "cutoff.json", "plots/cutoff.png"


def cutoff_words(prefix: dict) -> int:
    """The readiness cutoff in words: where the prefixes' rule turns the label."""
    return prefix["identified"] if prefix["readiness"] == "identified" else prefix["emergence"]


def focus_gap(p: np.ndarray, views: int) -> float:
    """Figure 5's focus gap of one map: the views' maps averaged, the mean of its top V2_FOCUS_GAP_TOP patches minus
    the mean of the rest."""
    ordered = np.sort(np.asarray(p, np.float64).reshape(views, -1).mean(axis=0))
    return float(ordered[-V2_FOCUS_GAP_TOP:].mean() - ordered[:-V2_FOCUS_GAP_TOP].mean())


def cutoff_curve(by_position: dict[int, list[tuple[float, bool, float]]]) -> list[dict]:
    """Per word position relative to the cutoff (0: the cutoff word): the pairs, their mean readiness score, the
    fraction the gate calls ready and the mean focus gap."""
    return [{"position": k, "pairs": len(v), "readiness": float(np.mean([r for r, _, _ in v])),
             "ready_fraction": float(np.mean([d for _, d, _ in v])), "focus_gap": float(np.mean([g for _, _, g in v]))}
            for k, v in sorted(by_position.items())]


def cutoff_plot(curve: list[dict], path: Path) -> None:
    """Figure 5 as the revision draws it: readiness and the focus gap against the word position, the cutoff marked
    (deterministic bytes: no timestamp in the PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import atomic_path

    x = [c["position"] for c in curve]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for ax, key, label in ((axes[0], "readiness", "mean readiness score r"),
                           (axes[1], "focus_gap", f"focus gap (top-{V2_FOCUS_GAP_TOP} mean - the rest's)")):
        ax.plot(x, [c[key] for c in curve], marker="o")
        ax.axvline(0, color="grey", linestyle="--", linewidth=1)
        ax.set_xlabel("word position relative to the readiness cutoff")
        ax.set_ylabel(label)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
