"""`prefixes`: four word-level streaming prefixes per frame, with readiness labels, keyed to the frames.

Reads only the frames' keys and instructions (never the images); one prefixes shard per frames shard. The rule is
in `language/prefixes.py`; referents in `language/referents.py`.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

from premover_data import __version__, layout
from premover_data.io import atomic_path, config_hash, sha256_file
from premover_data.language.prefixes import is_ready, prefix_text, prefix_word_counts
from premover_data.language.referents import ReferentWarning, task_referents
from premover_data.schema import PREFIXES
from premover_data.stages.base import shard_done, write_parquet_shard

INSTRUCTION_SOURCES = ("policy", "bddl", "stored")
FRAME_COLUMNS = ["frame_key", "episode", "suite", "task", "split", "frame_index", "instruction", "bddl_language",
                 "stored_instruction", "targets", "manipulated"]


@dataclass(frozen=True)
class PrefixesConfig:
    instruction: str = "policy"  # policy (the benchmark's prompt) | bddl (BDDL's :language) | stored (in the demo)
    seed: int = 0


@dataclass(frozen=True)
class PrefixShardJob:
    shard: int
    frames_file: Path
    sha256: str
    config: PrefixesConfig
    out: Path

    @property
    def fingerprint(self) -> str:
        return config_hash({"config": asdict(self.config), "input": self.sha256, "schema": PREFIXES.version,
                            "version": __version__})


def plan(frames_dir: Path, config: PrefixesConfig, out: Path) -> list[PrefixShardJob]:
    if config.instruction not in INSTRUCTION_SOURCES:
        raise ValueError(f"instruction must be one of {INSTRUCTION_SOURCES}, not {config.instruction!r}")
    return [PrefixShardJob(i, path, sha256_file(path), config, out) for i, path in enumerate(layout.shard_files(frames_dir))]


def choose_instruction(row: dict, source: str) -> tuple[str, str]:
    """The instruction to cut and its actual source: `stored` and `bddl` fall back to the policy's when absent."""
    if source == "bddl" and row["bddl_language"]:
        return row["bddl_language"], "bddl"
    if source == "stored" and row["stored_instruction"]:
        return row["stored_instruction"], "stored"
    return row["instruction"], "policy"


def run_shard(job: PrefixShardJob) -> dict:
    import pyarrow.parquet as pq

    done = shard_done(job.out, job.shard, job.fingerprint)
    if done is not None:
        return {**done, "skipped": True}
    frames = pq.read_table(job.frames_file, columns=FRAME_COLUMNS).to_pylist()
    ranks: dict[str, list[int]] = defaultdict(list)
    for row in frames:
        ranks[row["episode"]].append(row["frame_index"])
    rank_of = {(ep, k): r for ep, ks in ranks.items() for r, k in enumerate(sorted(ks))}
    referents, notes, rows = {}, [], []
    counts_seen: dict[str, set[int]] = defaultdict(set)
    for row in frames:
        instruction, source = choose_instruction(row, job.config.instruction)
        key = (f"{row['suite']}/{row['task']}", instruction, row["manipulated"], tuple(row["targets"]))
        if key not in referents:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ReferentWarning)
                referents[key] = task_referents(instruction, row["targets"], row["manipulated"], row["task"])
            notes += [str(w.message) for w in caught]
        ref = referents[key]
        span = ref.referents[ref.primary] if ref.found else None
        counts = prefix_word_counts(ref.num_words, ref.emergence, row["episode"],
                                    rank_of[(row["episode"], row["frame_index"])], job.config.seed)
        counts_seen[f"{row['suite']}/{row['task']}"].update(counts)
        for prefix_id, count in enumerate(counts):
            ready = is_ready(count, ref.emergence)
            rows.append({
                "frame_key": row["frame_key"], "episode": row["episode"], "suite": row["suite"], "task": row["task"],
                "split": row["split"], "frame_index": row["frame_index"], "prefix_id": prefix_id,
                "prefix": prefix_text(instruction, count), "prefix_words": count, "num_words": ref.num_words,
                "instruction": instruction, "instruction_source": source, "label": ready, "focus_applies": ready,
                "emergence": ref.emergence, "primary": ref.primary, "referent_status": ref.status,
                "referent_start": span.start if span else -1, "referent_end": span.end if span else -1})
    tasks = {k[0]: {"instruction": v.instruction, "emergence": v.emergence, "num_words": v.num_words,
                         "primary": v.primary, "status": v.status,
                         "referent": " ".join(v.referents[v.primary].words(v.instruction)) if v.found else None}
             for k, v in referents.items()}
    labels = defaultdict(lambda: [0, 0])
    for r in rows:
        labels[r["suite"]][int(r["label"])] += 1
    record = write_parquet_shard(job.out, job.shard, PREFIXES, rows, job.fingerprint, asdict(job.config),
                                 {str(job.frames_file): job.sha256}, frames=len(frames), rows=len(rows), tasks=tasks,
                                 warnings=notes, labels=dict(labels),
                                 counts_seen={k: sorted(v) for k, v in counts_seen.items()})
    return {**record, "skipped": False}


def emergence_histogram(tasks: dict[str, dict], out_png: Path) -> Path:
    """Bar chart of emergence points over tasks, in words and as a fraction of the instruction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    words = [t["emergence"] for t in tasks.values()]
    fractions = [t["emergence"] / t["num_words"] for t in tasks.values()]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    axes[0].hist(words, bins=range(1, max(words, default=1) + 2), align="left", rwidth=0.8, color="#3b6ea8")
    axes[0].set_xlabel("emergence point (words)")
    axes[0].set_ylabel("tasks")
    axes[1].hist(fractions, bins=10, range=(0, 1), rwidth=0.9, color="#a8553b")
    axes[1].set_xlabel("emergence point / instruction length")
    fig.suptitle(f"Where the primary target is first named ({len(words)} tasks)")
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return out_png
