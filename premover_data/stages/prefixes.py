"""`prefixes`: four word-level streaming prefixes per frame, with readiness labels, keyed to the frames.

Reads only the frames' keys and instructions (never the images); one prefixes shard per frames shard. The rule is
in `language/prefixes.py`; referents in `language/referents.py`.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass
from functools import cached_property
from enum import StrEnum
from pathlib import Path

from premover_data import parameters, paths
from premover_data.io import atomic_path, sha256_file
from premover_data.errors import ConfigError
from premover_data.language.prefixes import (Readiness, is_ready, prefix_text, prefix_word_counts, v2_frames,
                                             v2_word_counts)
from premover_data.language.referents import (ReferentWarning, destination_identified, object_statuses,
                                              task_referents)
from premover_data.parameters import param
from premover_data.recipes import Recipe, check_recipe
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage


class InstructionSource(StrEnum):
    policy = "policy"  # what the benchmark prompts with: LIBERO's from the task name, VLA-Arena's BDDL
    bddl = "bddl"  # the BDDL's :language
    stored = "stored"  # the demo file's own (VLA-Arena no-noops)


FRAME_COLUMNS = ["frame_key", "episode", "suite", "task", "split", "frame_index", "instruction", "bddl_language",
                 "stored_instruction", "targets", "manipulated", "scene_instances", "scene_categories"]


@dataclass(frozen=True)
class PrefixesConfig:
    instruction: InstructionSource = param(InstructionSource.policy, "Which instruction to cut: policy (the "
                                           "benchmark's prompt: LIBERO's from the task name, VLA-Arena's BDDL), bddl "
                                           "(BDDL's :language) or stored (the demo's own).")
    seed: int = parameters.seed()
    readiness: Readiness = param(Readiness.identified, "Where the label turns: identified (once the prefix singles "
                                 "the primary target out of the other instances of its category in the scene: the end "
                                 "of its referring expression, 'the black bowl between the plate and the ramekin'; "
                                 "where it is named when the scene holds no look-alike) or named (once it names the "
                                 "target's category: the paper's literal rule).")
    recipe: Recipe = parameters.recipe()
    hypotheses: str = param("", "A speech stage's hypotheses.json (its OUT/hypotheses.json): draw each frame's "
                            "prefixes from the recogniser's hypotheses of the instruction, misheard and revised words "
                            "included (for each word count, the first hypothesis holding that many words; the final "
                            "one for the whole), labelled by the words each conveys (language/hypotheses.py); "
                            "empty: cut from the instruction.", added=True)

    def __post_init__(self):
        parameters.check(self)


def choose_instruction(row: dict, source: str) -> tuple[str, str]:
    """The instruction to cut and its actual source: `stored` and `bddl` fall back to the policy's when absent."""
    if source == "bddl" and row["bddl_language"]:
        return row["bddl_language"], "bddl"
    if source == "stored" and row["stored_instruction"]:
        return row["stored_instruction"], "stored"
    return row["instruction"], "policy"


def prefix_rows(frames: list[dict], config: PrefixesConfig, heard: dict | None = None) -> tuple[list[dict], dict]:
    """The prefix rows of one shard's frames, and the shard's stats (referents per task, warnings, label counts,
    word counts seen). `heard`: a recogniser's hypotheses by instruction (language/hypotheses.py's read_hypotheses),
    the prefixes' source (`--hypotheses`)."""
    v2 = config.recipe.regions
    ranks: dict[str, list[int]] = defaultdict(list)
    for row in frames:
        ranks[row["episode"]].append(row["frame_index"])
    if v2:  # at most 16 frames of a demonstration
        ranks = {ep: v2_frames(ks) for ep, ks in ranks.items()}
        frames = [r for r in frames if r["frame_index"] in ranks[r["episode"]]]
    rank_of = {(ep, k): r for ep, ks in ranks.items() for r, k in enumerate(sorted(ks))}
    referents, notes, rows = {}, [], []
    counts_seen: dict[str, set[int]] = defaultdict(set)
    for row in frames:
        instruction, source = choose_instruction(row, config.instruction)
        scene = tuple(zip(row["scene_instances"], row["scene_categories"]))
        key = (f"{row['suite']}/{row['task']}", instruction, row["manipulated"], tuple(row["targets"]), scene)
        if key not in referents:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ReferentWarning)
                referents[key] = task_referents(instruction, row["targets"], row["manipulated"], row["task"],
                                                dict(scene))
            notes += [str(w.message) for w in caught]
        ref = referents[key]
        span = ref.referents[ref.primary] if ref.found else None
        turn = ref.turns(config.readiness)
        rank = rank_of[(row["episode"], row["frame_index"])]
        counts = (v2_word_counts(ref.num_words, turn, row["episode"], rank, config.seed) if v2 else
                  prefix_word_counts(ref.num_words, turn, row["episode"], rank, config.seed,
                                     include_turn=config.readiness == Readiness.identified))
        counts_seen[f"{row['suite']}/{row['task']}"].update(counts)
        drawn = ([(count, prefix_text(instruction, count), {}) for count in counts] if heard is None
                 else heard_prefixes(heard, instruction, counts, ref, row))
        for prefix_id, (count, text, columns) in enumerate(drawn):
            ready = is_ready(count, turn)
            rows.append({
                "frame_key": row["frame_key"], "episode": row["episode"], "suite": row["suite"], "task": row["task"],
                "split": row["split"], "frame_index": row["frame_index"], "prefix_id": prefix_id,
                "prefix": text, "prefix_words": count, "num_words": ref.num_words,
                "instruction": instruction, "instruction_source": source, "label": ready, "focus_applies": ready,
                "readiness": str(config.readiness), "emergence": ref.emergence, "identified": ref.identified,
                "lookalikes": list(ref.lookalikes), "primary": ref.primary, "referent_status": ref.status,
                "referent_start": span.start if span else -1, "referent_end": span.end if span else -1, **columns})
            if v2:
                rows[-1].update(v2_columns(text, count, ref, row, dict(scene)))
    tasks = {k[0]: {"instruction": v.instruction, "emergence": v.emergence, "identified": v.identified,
                    "lookalikes": list(v.lookalikes), "num_words": v.num_words, "primary": v.primary,
                    "status": v.status,
                    "referent": " ".join(v.referents[v.primary].words(v.instruction)) if v.found else None,
                    "identified_by": " ".join(v.instruction.split()[v.emergence:v.identified]) or None}
             for k, v in referents.items()}
    labels = defaultdict(lambda: [0, 0])
    for r in rows:
        labels[r["suite"]][int(r["label"])] += 1
    return rows, {"frames": len(frames), "tasks": tasks, "warnings": notes, "labels": dict(labels),
                  "counts_seen": {k: sorted(v) for k, v in counts_seen.items()}}


def heard_prefixes(heard: dict, instruction: str, counts: list[int], ref, frame: dict) -> list[tuple[int, str, dict]]:
    """A frame's prefixes drawn from the recogniser's hypotheses of its instruction: for each word count, the first
    hypothesis holding that many words (the final one for the whole), once each, in the order they were made; each
    as (the instruction's words it conveys, its text, its HEARD_PREFIX_FIELDS)."""
    from premover_data.language.hypotheses import Hearing, first_holding, instruction_key, revised
    from premover_data.language.referents import referring_words

    timed = heard[instruction_key(instruction)]
    texts = [text for _, text in timed]
    scene = dict(zip(frame["scene_instances"], frame["scene_categories"]))
    hearing = Hearing.of(instruction, referring_words(ref, frame.get("destination"), scene))
    picked = sorted({first_holding(texts, count, ref.num_words) for count in counts})
    return [(hearing.conveyed(texts[i]), texts[i],
             {"hypothesis_s": float(timed[i][0]), "hypothesis_words": len(texts[i].split()),
              "hypothesis_final": i == len(texts) - 1, "hypothesis_revised": revised(texts[i], texts[-1])})
            for i in picked]


def v2_columns(prefix: str, count: int, ref, frame: dict, scene: dict[str, str]) -> dict:
    """Recipe v2's columns of a prefix: what it identifies, and the status of every other scene instance."""
    destination, span = frame["destination"], ref.referents[ref.primary] if ref.found else None
    words = destination_identified(ref.instruction, destination, scene, span.end if span else 0)
    target, reached = count >= ref.identified, words is not None and count >= words
    return {"target_identified": target, "destination": destination, "destination_words": -1 if words is None
            else words, "destination_identified": reached,
            "object_status": object_statuses(prefix, scene, frame["manipulated"], destination, target, reached)}


class PrefixesStage(Stage[PrefixesConfig]):
    """Frames in (keys and instructions only), prefix shards out: one per frames shard."""

    name = "prefixes"
    templates = {"shard": paths.SHARD}

    def __init__(self, config: PrefixesConfig, out: Path, frames_dir: Path):
        super().__init__(config, out)
        self.frames_dir = Path(frames_dir)

    @property
    def schema(self):
        return self.config.recipe.prefixes_schema(heard=bool(self.config.hypotheses))

    def input_folders(self) -> list[Path]:
        return [self.frames_dir]

    def plan(self) -> Plan:
        from premover_data.artifacts.frames import Frames

        frames = Frames(self.frames_dir).nonempty("prefixes")
        check_recipe(self.config.recipe, "prefixes", frames)
        files = frames.files
        heard = {}
        if self.config.hypotheses:
            self.check_heard(files)  # a missing or bad file, or an instruction it lacks: one line
            heard = {self.config.hypotheses: sha256_file(Path(self.config.hypotheses))}
        return Plan([self.job(i, {str(path): sha256_file(path), **heard}) for i, path in enumerate(files)])

    @cached_property
    def heard(self) -> dict | None:
        """`--hypotheses`, read once (a bad file is one line)."""
        from premover_data.language.hypotheses import read_hypotheses

        return read_hypotheses(Path(self.config.hypotheses), "--hypotheses ") if self.config.hypotheses else None

    def check_heard(self, files: list[Path]) -> None:
        """Every instruction the prefixes are cut from has hypotheses in `--hypotheses`; else one line now."""
        import pyarrow.parquet as pq

        from premover_data.language.hypotheses import instruction_key

        heard = self.heard
        for path in files:
            for row in pq.read_table(path, columns=["instruction", "bddl_language", "stored_instruction"]).to_pylist():
                instruction, _ = choose_instruction(row, self.config.instruction)
                if instruction_key(instruction) not in heard:
                    raise ConfigError(f"--hypotheses {self.config.hypotheses}: no hypotheses of the instruction "
                                      f"{instruction!r} ({path}): speak the frames' suites with the speech stage")

    def run_one(self, job: Job, state) -> ShardResult:
        import pyarrow.parquet as pq

        path = next(iter(job.inputs))  # the frames shard (then the hypotheses file)
        columns = FRAME_COLUMNS + (["destination"] if self.config.recipe.regions else [])
        rows, stats = prefix_rows(pq.read_table(path, columns=columns).to_pylist(), self.config, self.heard)
        return self.result(job, len(rows), [self.write_rows(job, rows)], **stats)

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        tasks, labels, seen = {}, {}, {}
        for r in results:
            tasks.update(r.stats["tasks"])
            for suite, (neg, pos) in r.stats["labels"].items():
                labels.setdefault(suite, [0, 0])
                labels[suite][0] += neg
                labels[suite][1] += pos
            for task, counts in r.stats["counts_seen"].items():
                seen.setdefault(task, set()).update(counts)
        notes = sorted({w for r in results for w in r.stats["warnings"]})
        balance = {suite: round(pos / max(neg + pos, 1), 4) for suite, (neg, pos) in sorted(labels.items())}
        uncovered = {task: sorted(set(range(1, tasks[task]["num_words"] + 1)) - counts)
                     for task, counts in seen.items()}
        if tasks:
            emergence_histogram(tasks, self.out / "meta" / "emergence.png")
        frames = sum(r.stats["frames"] for r in results)
        shares = ", ".join(f"{suite} {share:.0%}" for suite, share in balance.items())
        return self.conclude(
            results, run, warnings=notes,
            headline=f"{sum(r.rows for r in results)} prefixes for {frames} frames ({sum(r.skipped for r in results)} "
                     f"shards already done); ready: {shares}; report: {self.out / paths.REPORT}",
            report={"frames": frames, "label_balance_positive_fraction": balance, "labels_neg_pos": labels,
                    "tasks": tasks, "word_counts_missing": {t: m for t, m in uncovered.items() if m}})


def emergence_histogram(tasks: dict[str, dict], out_png: Path) -> Path:
    """Per task, the word where the primary target is named and the word where it is identified among its
    look-alikes, against the instruction's length."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted(tasks)
    y = range(len(names))
    fig, ax = plt.subplots(figsize=(9, 1.2 + 0.22 * len(names)))
    ax.barh(y, [tasks[n]["num_words"] for n in names], color="#e4e4e4", label="instruction (words)")
    ax.scatter([tasks[n]["emergence"] for n in names], y, marker="o", color="#3b6ea8", zorder=3,
               label="named: its category's words")
    ax.scatter([tasks[n]["identified"] for n in names], y, marker="x", color="#a8553b", zorder=4, s=48,
               label="identified: singled out of its look-alikes")
    ax.set_yticks(list(y), [n.split("/")[-1][:60] for n in names], fontsize=6)
    ax.invert_yaxis()
    ax.set_xlabel("words of the instruction")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)  # beside the data, not over it
    ax.set_title(f"Where the primary target is named and where it is identified ({len(names)} tasks)", fontsize=9)
    fig.tight_layout()
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")  # the task names and the legend whole
    plt.close(fig)
    return out_png
