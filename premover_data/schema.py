"""Every artifact's schema and every number of the data contract, declared once (the method's own numbers: paper.py). Writers are given the pyarrow
schema built here; the readers in `artifacts/` validate with it."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pyarrow as pa

from premover_data.errors import ArtifactError

GRID = 16  # the backbone's patch grid per view: 224 px / 14 px patches
PATCHES = GRID * GRID  # image tokens per view
STATE_DIM = 8  # eef position (3), eef axis-angle (3), gripper finger positions (2): openpi's LIBERO state
VIEWS = ("agentview", "eye_in_hand")

# The hidden-state cache's safetensors keys.
TENSOR_IMAGE = "image"  # (pairs, image tokens, d): image-patch hidden states of each pair
TENSOR_LANG = "lang"  # (prefix tokens of all pairs, d): each prefix's own tokens, packed
# Recipe v2's cache: those two per stored layer k (`image.k`, `lang.k`: layer_key), and per pair, for every layer,
# the readiness head's pooled inputs: the mean of the image patches and of the prompt's language tokens.
TENSOR_POOLED_IMAGE = "pooled_image"  # (pairs, every layer, d)
TENSOR_POOLED_LANG = "pooled_lang"  # (pairs, every layer, d): padding excluded


def layer_key(tensor: str, layer: int) -> str:
    return f"{tensor}.{layer}"

BYTES_PER_ELEMENT = {"bfloat16": 2, "float16": 2, "float32": 4}

# Hugging Face `datasets`' Image feature: a struct of the encoded bytes and an optional path, declared in the
# Parquet schema's "huggingface" metadata so `load_dataset("parquet")` and the Hub viewer decode it as an image.
IMAGE_STRUCT = pa.struct([pa.field("bytes", pa.binary()), pa.field("path", pa.string())])


class SchemaError(ArtifactError):
    """A table that does not match its declared schema; lists every mismatch."""


@dataclass(frozen=True)
class Field:
    name: str
    type: pa.DataType
    doc: str
    nullable: bool = False
    hf_feature: dict | None = None  # the column's Hugging Face `datasets` feature, where inference would miss it

    def arrow(self) -> pa.Field:
        return pa.field(self.name, self.type, nullable=self.nullable, metadata={"doc": self.doc})


@dataclass(frozen=True)
class TableSchema:
    name: str
    version: int
    fields: tuple[Field, ...]

    def arrow(self, metadata: dict[str, str] | None = None) -> pa.Schema:
        meta = {"premover.schema": self.name, "premover.schema_version": str(self.version), **(metadata or {})}
        features = {f.name: f.hf_feature for f in self.fields if f.hf_feature}
        if features:
            meta["huggingface"] = json.dumps({"info": {"features": features}}, sort_keys=True)
        return pa.schema([f.arrow() for f in self.fields], metadata=meta)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def validate(self, schema: pa.Schema, where=None) -> None:
        """Raise one SchemaError naming every missing, extra or mistyped column (and `where`, a file)."""
        problems = []
        declared = {f.name: f for f in self.fields}
        for f in self.fields:
            if f.name not in schema.names:
                problems.append(f"missing column {f.name}")
            elif not schema.field(f.name).type.equals(f.type):
                problems.append(f"column {f.name} is {schema.field(f.name).type}, expected {f.type}")
        problems += [f"unexpected column {n}" for n in schema.names if n not in declared]
        found = (schema.metadata or {}).get(b"premover.schema_version")
        if found is not None and int(found) != self.version:
            problems.append(f"schema version {found.decode()}, expected {self.version}: re-run the stage")
        if problems:
            raise SchemaError((f"{where}: " if where else "") + f"{self.name}: " + "; ".join(problems))

    def table(self, rows: list[dict], metadata: dict[str, str] | None = None) -> pa.Table:
        schema = self.arrow(metadata)
        return pa.Table.from_pylist(rows, schema=schema)

    def markdown(self) -> str:
        lines = ["| column | type | meaning |", "| --- | --- | --- |"]
        lines += [f"| `{f.name}` | `{f.type}` | {f.doc} |" for f in self.fields]
        return "\n".join(lines)


def _view_fields(view: str) -> tuple[Field, ...]:
    coverage = pa.list_(pa.float16(), PATCHES)
    return (
        Field(f"{view}_image", IMAGE_STRUCT, f"{view} RGB as the policy sees it: {{bytes: PNG, path: null}}, the "
                                             "Hugging Face Image feature (PNG: lossless, the backbone must see exactly "
                                             "the rendered pixels)", nullable=True, hf_feature={"_type": "Image"}),
        Field(f"{view}_coverage", coverage, "fraction of each of the 16x16 patches (row-major) covered by the union "
                                            "of the target instances"),
        Field(f"{view}_mask", pa.list_(pa.bool_(), PATCHES), "patch mask of the union: coverage >= mask_threshold; "
                                                             "the focus loss's m*"),
        Field(f"{view}_target_coverage", pa.list_(coverage), "per-target patch coverage, in `targets` order"),
        Field(f"{view}_target_visible", pa.list_(pa.bool_()), "per target: any pixel of it in view"),
        Field(f"{view}_empty", pa.bool_(), "no patch of the union mask is set (targets out of view): kept, flagged"),
    )


FRAMES = TableSchema("frames", 4, (
    Field("frame_key", pa.string(), "<episode>/<frame_index, 5 digits>: unique key of the frame"),
    Field("episode", pa.string(), "<benchmark>/<suite>/<task>/demo_<n>"),
    Field("benchmark", pa.string(), "libero or vla_arena"),
    Field("suite", pa.string(), "libero_spatial, ...; VLA-Arena: <suite>/level_<n>"),
    Field("task", pa.string(), "the task's file name without .bddl"),
    Field("demo_index", pa.int32(), "n of demo_<n> in the file"),
    Field("split", pa.string(), "train, calibration, evaluation or unassigned, by the manifest's rule"),
    Field("frame_index", pa.int32(), "k: the frame shows states[k] (the state before actions[k])"),
    Field("num_steps", pa.int32(), "the demo's length T"),
    Field("instruction", pa.string(), "the policy-facing instruction (LIBERO: from the task name; VLA-Arena: BDDL)"),
    Field("bddl_language", pa.string(), "the BDDL's (:language ...)", nullable=True),
    Field("stored_instruction", pa.string(), "an instruction the demo file stores (VLA-Arena no-noops)", nullable=True),
    Field("targets", pa.list_(pa.string()), "target instances: :obj_of_interest, regions mapped to their fixture, "
                                            "plus the manipulated object"),
    Field("manipulated", pa.string(), "the instance the task moves (first argument of the first placement goal)"),
    Field("scene_instances", pa.list_(pa.string()), "every object and fixture instance the task's BDDL declares"),
    Field("scene_categories", pa.list_(pa.string()), "their BDDL categories, aligned (look-alikes share one)"),
    Field("scene", pa.string(), "where the scene's fixture poses come from: recorded (the demo's own model_file), "
                                "recorded-poses (LIBERO's BDDL build, the demo's poses patched in), borrowed "
                                "(another file's model_file: --scene-from) or bddl (a fresh build from the BDDL: "
                                "guessed poses); the last two are flagged"),
    Field("state", pa.list_(pa.float32(), STATE_DIM), "eef position, eef axis-angle, gripper qpos (robosuite's "
                                                      "robot0_eef_pos, quat2axisangle(robot0_eef_quat), "
                                                      "robot0_gripper_qpos) for the backbone's prompt"),
    *(f for view in VIEWS for f in _view_fields(view)),
))

# Recipe v2's frames (recipes.py): FRAMES and what the revision's regions are built from.
FRAMES_V2 = TableSchema("frames_v2", 1, (
    *FRAMES.fields,
    Field("destination", pa.string(), "where the manipulated object goes: the instance of the BDDL's first "
                                      "placement goal's second argument; null for a task without one",
          nullable=True),
    Field("grasp_step", pa.int32(), "the demo's first step whose recorded gripper command closes; null: never",
          nullable=True),
    Field("phase", pa.string(), "whose region this frame supervises: target (the manipulated object) through "
                                "grasp_step + 3, destination after (recipes.frame_phase)"),
    *(Field(f"{view}_instance_coverage", pa.list_(pa.list_(pa.float16(), PATCHES)),
            f"{view}: per scene instance (scene_instances order; objects and fixtures), the fraction of each "
            f"16x16 patch it covers") for view in VIEWS),
))


PREFIXES = TableSchema("prefixes", 2, (
    Field("frame_key", pa.string(), "the frame this prefix belongs to (frames.frame_key)"),
    Field("episode", pa.string(), "<benchmark>/<suite>/<task>/demo_<n>"),
    Field("suite", pa.string(), "as in frames"),
    Field("task", pa.string(), "as in frames"),
    Field("split", pa.string(), "as in frames"),
    Field("frame_index", pa.int32(), "as in frames"),
    Field("prefix_id", pa.int8(), "0..3, in order of increasing length"),
    Field("prefix", pa.string(), "the first `prefix_words` whitespace words of the instruction"),
    Field("prefix_words", pa.int32(), "words in the prefix"),
    Field("num_words", pa.int32(), "words in the full instruction"),
    Field("instruction", pa.string(), "the instruction the prefixes are cut from"),
    Field("instruction_source", pa.string(), "policy | bddl | stored: which instruction (a stage parameter)"),
    Field("label", pa.bool_(), "readiness label y: the prefix has reached the word where the rule turns it"),
    Field("focus_applies", pa.bool_(), "whether the focus loss applies (= label)"),
    Field("readiness", pa.string(), "the rule: identified | named (language/prefixes.py; a stage parameter)"),
    Field("emergence", pa.int32(), "words in the first prefix that names the primary target"),
    Field("identified", pa.int32(), "words in the first prefix that singles it out of its look-alikes (= emergence "
                                    "when the scene holds none)"),
    Field("lookalikes", pa.list_(pa.string()), "other instances of the primary target's category in the scene"),
    Field("primary", pa.string(), "the instance whose referent decides readiness (normally the manipulated one)"),
    Field("referent_status", pa.string(), "manipulated | other-target | fallback (see language/referents.py)"),
    Field("referent_start", pa.int32(), "first word of the primary referent (-1 when not found)"),
    Field("referent_end", pa.int32(), "one past its last word (-1 when not found)"),
))

# Recipe v2's prefixes (recipes.py): PREFIXES and what the prefix identifies, for the regions (artifacts/regions.py).
PREFIXES_V2 = TableSchema("prefixes_v2", 1, (
    *PREFIXES.fields,
    Field("target_identified", pa.bool_(), "the prefix identifies the primary target (its `identified` words)"),
    Field("destination", pa.string(), "the frames' destination instance", nullable=True),
    Field("destination_words", pa.int32(), "words in the first prefix that identifies the destination (-1: none)"),
    Field("destination_identified", pa.bool_(), "the prefix identifies the destination"),
    Field("object_status", pa.list_(pa.string()), "per frames.scene_instances: target | destination | excluded (a "
                                                  "look-alike the prefix rules out) | named | unnamed | surface"),
))


# Prefixes drawn from a streaming recogniser's hypotheses (`prefixes --hypotheses FILE`): `prefix` is a
# hypothesis as the recogniser made it (misheard and later revised words included) and `prefix_words` the
# instruction's words it conveys (language/hypotheses.py), from which the label is computed.
HEARD_PREFIX_FIELDS = (
    Field("hypothesis_s", pa.float64(), "when the recogniser made the hypothesis, s into the instruction's audio"),
    Field("hypothesis_words", pa.int32(), "words in the hypothesis"),
    Field("hypothesis_final", pa.bool_(), "it is the recogniser's final hypothesis"),
    Field("hypothesis_revised", pa.bool_(), "a later hypothesis changed or dropped one of its words (the final one "
                                            "does not begin with them)"),
)


def heard_variant(base: TableSchema) -> TableSchema:
    return TableSchema(f"{base.name}_heard", 1, (*base.fields, *HEARD_PREFIX_FIELDS))


PREFIXES_HEARD, PREFIXES_V2_HEARD = heard_variant(PREFIXES), heard_variant(PREFIXES_V2)


HIDDEN_INDEX = TableSchema("hidden_index", 1, (
    Field("frame_key", pa.string(), "the frame (frames.frame_key)"),
    Field("prefix_id", pa.int8(), "the prefix (prefixes.prefix_id)"),
    Field("split", pa.string(), "as in frames"),
    Field("label", pa.bool_(), "readiness label y (prefixes.label)"),
    Field("shard", pa.int32(), "tensors shard number (templates.tensors)"),
    Field("row", pa.int32(), "row of this pair in the shard's `image` tensor"),
    Field("lang_offset", pa.int64(), "first row of this pair's prefix tokens in the shard's `lang` tensor"),
    Field("lang_len", pa.int32(), "number of prefix tokens (the instruction prefix's own tokens)"),
    Field("token_start", pa.int32(), "position of the first prefix token in the prompt (BOS is 0)"),
    Field("token_end", pa.int32(), "one past the last prefix token in the prompt"),
    Field("layer", pa.int32(), "language-model layer: the output of language_model.layers[layer]"),
    Field("backbone", pa.string(), "sha256 of the checkpoint's weights"),
    Field("prompt_format", pa.string(), "openpi (text only), openpi_state or lerobot (text and discretised "
                                        "state)"),
))


ROLLOUT_EPISODES = TableSchema("rollout_episodes", 2, (
    Field("suite", pa.string(), "the suite: LIBERO's, or VLA-Arena's as <suite>/level_<n> (its 1.0.0 name)"),
    Field("task_index", pa.int32(), "the task's index in the suite (LIBERO's order)"),
    Field("task", pa.string(), "the task's name"),
    Field("episode", pa.int32(), "index of the task's packaged initial state the episode starts from"),
    Field("protocol", pa.string(), "full, naive or premover (rollout/clock.py)"),
    Field("alpha", pa.float32(), "injection floor (1: no injection)"),
    Field("top_k", pa.int32(), "K of the readiness score"),
    Field("instruction", pa.string(), "the prompt revealed token by token"),
    Field("prompt_tokens", pa.int32(), "its tokenizer tokens"),
    Field("success", pa.bool_(), "the environment's success before the step limit"),
    Field("steps", pa.int32(), "simulator steps from the first revealed token to the terminal state (holds "
                               "included)"),
    Field("horizon", pa.int32(), "the step limit: the typing window plus the suite's acting budget"),
    Field("held_steps", pa.int32(), "steps the robot held (no policy action sent)"),
    Field("acting_steps", pa.int32(), "steps that sent a policy action: steps - held_steps"),
    Field("replan_steps", pa.int32(), "actions executed from each predicted chunk before the next forward"),
    Field("commit_step", pa.int32(), "first step a policy action was sent (-1: never)"),
    Field("commit_tokens", pa.int32(), "tokens visible at the commit step (-1: never)"),
    Field("wall_clock_s", pa.float64(), "steps / POLICY_HZ: the paper's wall-clock time"),
    Field("forwards", pa.int32(), "policy forwards run"),
    Field("readiness", pa.list_(pa.float32()), "r_t of every forward, in order"),
    Field("readiness_steps", pa.list_(pa.int32()), "the step of each r_t"),
    Field("error", pa.string(), "why the episode failed inside the simulator or policy", nullable=True),
))

@dataclass(frozen=True)
class Columns:
    """Columns a variant of a run adds to a table (its seeds, its clock's, its delivery's) and the suffix they add
    to the table's name."""

    suffix: str
    fields: tuple[Field, ...]


SEED = Field("seed", pa.int32(), "the evaluation seed: the episode's policy noise and simulator seed (rollout/tasks.py)")

# Evaluation seeds (`--seeds`, the revision's three): the seed each episode ran under.
SEEDED = Columns("seeded", (SEED,))

# The measured clock (`--clock host`, rollout/clocks.py): its seed (--seed without --seeds) and the measured times,
# in seconds; `wall_clock_s` stays steps / POLICY_HZ.
MEASURED = Columns("measured", (
    SEED,
    Field("period_s", pa.float64(), "the calibrated idle control period: held and settle ticks last at least this"),
    *(Field(name, pa.float64(), doc, nullable=True) for name, doc in (  # null: the episode's scene was not built
        ("measured_wall_s", "the revision's Wall: episode_s - reset_s - settle_s (= waiting_s + acting_s)"),
        ("episode_s", "host time from before the resets to the end of the loop"),
        ("reset_s", "host time of the policy-noise and environment resets"),
        ("settle_s", "host time of the settle steps (paced: each at least period_s)"),
        ("waiting_s", "host time of the held steps (paced: each at least period_s)"),
        ("acting_s", "host time of the steps that sent a policy action"))),
    Field("check_s", pa.list_(pa.float64()), "each step's prefix check, s after the clock started (the first settle "
                                             "step's tick): the visible prefix is what had arrived by then"),
))

# A streaming recogniser's hypotheses as the delivery (`--delivery hypotheses:FILE`): what the gate committed on,
# and whether the recogniser took it back.
HEARD = Columns("heard", (
    Field("commit_text", pa.string(), "the hypothesis visible at the commit step ('': never committed)"),
    Field("final_text", pa.string(), "the recogniser's final hypothesis"),
    Field("commit_revised", pa.bool_(), "a word of the hypothesis committed on was later revised: the final "
                                        "hypothesis does not begin with its words (false: never committed)"),
))

# Consensus-guided execution (`--protocol consensus`, rollout/guided.py): when it started, why it ended, every query.
CONSENSUS_STEP = pa.struct([("step", pa.int32()), ("visible", pa.int32()),
                            ("hypotheses", pa.list_(pa.list_(pa.int32()))), ("scores", pa.list_(pa.float64())),
                            ("shared", pa.int32()), ("executed", pa.int32()), ("decision", pa.string())])
CONSENSUS = Columns("guided", (
    Field("consensus_armed_at", pa.int32(), "the step of the first executed gripper close, which starts consensus "
                                            "(-1: none, or another protocol)"),
    Field("consensus_resumed", pa.string(), "why ordinary execution resumed: converged, agreement, complete, no "
                                            "region ('': it did not, or another protocol)"),
    Field("consensus_steps", pa.list_(CONSENSUS_STEP), "each query: its step, the units visible (words, or tokens), the hypotheses' "
                                                      "patches (flat map indices) and softmax scores, the actions "
                                                      "the chunks share, those executed, the decision (shared, "
                                                      "hold, or why it resumed)"),
))
NO_CONSENSUS = {"consensus_armed_at": -1, "consensus_resumed": "", "consensus_steps": []}  # another protocol's


def rollout_episodes(*parts: Columns) -> TableSchema:
    """The rollout's episodes: ROLLOUT_EPISODES and the columns of the variants the run uses, in order (its seeds or
    its clock's, its delivery's), named by them (rollout_episodes_seeded, _measured, _seeded_heard, ...). A
    composition is version 1 of its name."""
    if not parts:
        return ROLLOUT_EPISODES
    return TableSchema("_".join((ROLLOUT_EPISODES.name, *(p.suffix for p in parts))), 1,
                       (*ROLLOUT_EPISODES.fields, *(f for p in parts for f in p.fields)))

# The speech stage's instructions (stages/speech.py): one row per task, its instruction spoken and recognised.
SPEECH_INSTRUCTIONS = TableSchema("speech_instructions", 3, (
    Field("suite", pa.string(), "the suite (LIBERO's, or VLA-Arena's <suite>/level_<n>)"),
    Field("task_index", pa.int32(), "the task's index in the suite"),
    Field("task", pa.string(), "the task's name"),
    Field("instruction", pa.string(), "the words spoken: the instruction as the prompt cleans it"),
    Field("engine", pa.string(), "the synthesiser (flite, espeak-ng) and its voice, as engine:voice"),
    Field("target_wpm", pa.float64(), "the speaking rate asked for, words a minute over active speech"),
    Field("control", pa.float64(), "the synthesiser's rate control that made it (flite: duration_stretch; "
                                   "espeak-ng: its words a minute)"),
    Field("duration_s", pa.float64(), "the audio's length"),
    Field("active_start_s", pa.float64(), "where speech starts (the leading silence trimmed)"),
    Field("active_end_s", pa.float64(), "where speech ends"),
    Field("wpm", pa.float64(), "the measured rate: words a minute over the active span"),
    Field("audio_sha256", pa.string(), "SHA-256 of the audio (16 kHz mono 16-bit PCM, as a WAV file's samples)"),
    Field("audio", pa.binary(), "the audio as a WAV file, where --keep-audio asked", nullable=True),
    Field("recogniser", pa.string(), "the streaming recogniser and its language model"),
    Field("chunk_s", pa.float64(), "the audio fed to it at a time"),
    Field("clock", pa.string(), "audio: a hypothesis at the end of the audio that made it; live: when this machine, "
                                "decoding in real time, gave it (measured: speech/recognition.py)"),
    Field("partials", pa.list_(pa.struct([("time_s", pa.float64()), ("text", pa.string())])),
          "every change of the streaming hypothesis, when the chunk that made it was heard (`clock`): revisions "
          "included"),
    Field("words", pa.list_(pa.struct([("word", pa.string()), ("start_s", pa.float64()), ("end_s", pa.float64()),
                                       ("settled_s", pa.float64())])),
          "the final hypothesis: each word's span in the audio (its end: its arrival) and when it settled"),
    Field("transcript", pa.string(), "the final hypothesis's text"),
    Field("final_s", pa.float64(), "when the final hypothesis came: the audio's end, or on the live clock when its "
                                   "pass ended"),
    Field("wer", pa.float64(), "its word error rate against the instruction (jiwer; case and punctuation aside)"),
    Field("live_wer", pa.float64(), "the word error rate of the stream's last partial as the audio ended (none: "
                                    "1): what a gate acting on the live stream had heard, where the final "
                                    "hypothesis comes after the audio"),
    Field("said_s", pa.list_(pa.float64()), "when each instruction word had been said: its end in the audio, by "
                                             "pocketsphinx's forced alignment to the words (none where it could "
                                             "not place them all)", nullable=True),
    Field("stream_wer", pa.float64(), "the live stream's word error rate as a gate sees it: the mean over its "
                                      "partials of each against the words said by its time", nullable=True),
    Field("revisions", pa.int32(), "partials that changed or dropped a word the partial before held"),
    Field("arrival_s", pa.list_(pa.float64()), "each instruction word's arrival: its aligned recognised word's end "
                                                "(a dropped word: the next one's), non-decreasing"),
    Field("decode_s", pa.list_(pa.float64()), "on the live clock: each chunk's decode as measured here, in "
                                              "seconds, then the final pass's (none on the audio clock)",
          nullable=True),
))
