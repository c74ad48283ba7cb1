"""`speech`: every instruction of the chosen suites spoken and recognised as a stream (the revision's
speaking condition, arXiv 2605.12160, Appendix D), one shard per suite, resumable.

For each task: the instruction (as the prompt cleans it) synthesised at `--wpm` over active speech
(speech/synthesis.py: flite's slt by default, espeak-ng), fed to pocketsphinx in `--chunk-s` chunks
(speech/recognition.py; its default language model, or one of the benchmarks' instructions: `--language-model
instructions`), and recorded (`SPEECH_INSTRUCTIONS`): the audio's checksum (the audio itself with `--keep-audio`),
its measured rate, every partial hypothesis with its time, the final words with their times and when each settled,
the transcript, its word error rate and the live stream's (its last partial as the audio ended: what a gate
acting on the stream had heard; and its partials' mean, each against the words said by its time, from a forced
alignment of the audio to the instruction), and each instruction word's arrival (its aligned recognised word's
end).

Outputs: `data/shard-NNNNN.parquet`; `schedule.json`, the arrivals as a rollout delivery schedule (`premover-data
rollout --delivery schedule:OUT/schedule.json`: the revision's replay of recorded word times); `hypotheses.json`,
every partial hypothesis with its time and the final one at the audio's end (`--delivery
hypotheses:OUT/hypotheses.json`: the visible prefix is what the recogniser believed at each check, revisions and
all); meta/report.json's word error rates (final and live) and measured rate per suite and over all. The same
inputs and parameters give the same bytes: the engines are deterministic (XTTS's sampling under a fixed seed:
speech/xtts.py); the recogniser's speed goes to meta/run.json only. `--clock live` is the exception, and says so in
meta/info.json: every hypothesis, the final's and the arrivals come when this machine, decoding in real time, would
have given them (each decode's measured time, recorded in the row), so a slow recogniser's delay is on the
rollout's clock too.
"""

from __future__ import annotations

import hashlib
import io
import time
import wave
from dataclasses import dataclass, replace
from pathlib import Path

from premover_data import paths
from premover_data.errors import ConfigError
from premover_data import parameters
from premover_data.parameters import param
from premover_data.schema import SPEECH_INSTRUCTIONS
from premover_data.speech.paraphrases import FILE as PARAPHRASES_FILE
from premover_data.speech.paraphrases import SUITE as PARAPHRASES
from premover_data.speech.recognition import Clock, LanguageModel, Recogniser
from premover_data.speech.synthesis import SAMPLE_RATE, Engine
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage

LIBERO_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")
RECOGNISER = "pocketsphinx 5.1.1 en-us"
WPM_RANGE = (20.0, 500.0)  # slower or faster than any speaker (or synthesiser) speaks a word at a time
MAX_CHUNK_S = 10.0  # a recogniser fed more at a time is no longer streaming


@dataclass(frozen=True)
class SpeechConfig:
    suites: tuple[str, ...] = param(LIBERO_SUITES, "Suites whose instructions to speak: LIBERO's, VLA-Arena's as "
                                                   "<suite>/level_<n>, or paraphrases (twenty held-out rewordings "
                                                   "of LIBERO's: speech/paraphrases.yaml).")
    tasks: tuple[int, ...] = param((), "Task indices in each suite, e.g. 0-9; empty: all of them.")
    engine: Engine = param(Engine.flite, "The synthesiser: flite or espeak-ng (Debian's), or xtts (XTTS-v2, the "
                                         "revision's: its model folder, --xtts-model).")
    voice: str = param("", "The engine's voice; empty: flite's slt, espeak-ng's en-us. XTTS: a speaker of the "
                           "model's speakers_xtts.pth, or a reference .wav file (3 s or more) to clone.")
    wpm: float = param(150.0, "The speaking rate, words a minute over active speech, 20 to 500 (the revision's "
                              "speaking condition: 150, Fair-Speech's median).")
    chunk_s: float = param(0.1, "Audio fed to the streaming recogniser at a time, in seconds (at most 10).")
    language_model: LanguageModel = param(LanguageModel.default, "The recogniser's language model: default "
                                          "(pocketsphinx's English), or instructions (a trigram model of every "
                                          "packaged LIBERO and VLA-Arena instruction: speech/language_model.py).")
    keep_audio: bool = param(False, "Also store each instruction's audio (a WAV file) in its row.")
    recogniser: Recogniser = param(Recogniser.pocketsphinx, "The streaming recogniser: pocketsphinx (offline, its "
                                   "English model in its wheel), or faster-whisper (the revision's, run online: "
                                   "the audio so far re-transcribed every --chunk-s; its model: --whisper-model).",
                                   added=True)
    whisper_model: str = param("", "faster-whisper's model: a CTranslate2 folder (model.bin, config.json, "
                               "tokenizer.json), e.g. Systran/faster-whisper-large-v3's, the revision's; or tiny.en, "
                               "the packaged model the whisper extra installs (speech/whisper_models.py).",
                               added=True)
    clock: Clock = param(Clock.audio, "When the recogniser's hypotheses come: audio (at the end of the audio that "
                         "made each, the same bytes run to run), or live (when this machine, decoding in real time, "
                         "would give each: its measured decode times added, so not byte-reproducible).", added=True)
    xtts_model: str = param("", "XTTS-v2's model folder (config.json, model.pth, vocab.json, speakers_xtts.pth: "
                            "coqui's release), with --engine xtts.", added=True)

    def __post_init__(self):
        parameters.check(self)
        if not WPM_RANGE[0] <= self.wpm <= WPM_RANGE[1]:
            raise ConfigError(f"--wpm {self.wpm:g}: a speaking rate from {WPM_RANGE[0]:g} to {WPM_RANGE[1]:g} words "
                              f"a minute")
        if not 0 < self.chunk_s <= MAX_CHUNK_S:
            raise ConfigError(f"--chunk-s {self.chunk_s:g}: more than 0 and at most {MAX_CHUNK_S:g} s")
        if self.recogniser == Recogniser.faster_whisper and self.language_model != LanguageModel.default:
            raise ConfigError(f"--language-model {self.language_model}: pocketsphinx's; faster-whisper has none")
        if (self.recogniser == Recogniser.faster_whisper) != bool(self.whisper_model):
            raise ConfigError("--whisper-model: give it with --recogniser faster-whisper, and only then")
        if (self.engine == Engine.xtts) != bool(self.xtts_model):
            raise ConfigError("--xtts-model: give it with --engine xtts, and only then")

    @property
    def spoken_by(self) -> str:
        return f"{self.engine}:{self.voice or self.engine.default_voice}"

    @property
    def recognised_by(self) -> str:
        """The recogniser as the rows, meta/info.json and the schedule and hypotheses files name it."""
        live = ", on the live clock" if self.clock == Clock.live else ""
        if self.recogniser == Recogniser.faster_whisper:
            from importlib.metadata import version

            from premover_data.speech.recognition import AGREEMENT

            return (f"faster-whisper {version('faster-whisper')} {self.whisper_model}, online, "
                    f"LocalAgreement-{AGREEMENT}{live}")
        return f"{RECOGNISER}, language model: {self.language_model}{live}"

    def recognise(self, pcm):
        from premover_data.speech.recognition import recognise, recognise_whisper

        if self.recogniser == Recogniser.faster_whisper:
            heard = recognise_whisper(pcm, self.whisper_model, self.chunk_s)
        else:
            heard = recognise(pcm, self.chunk_s, self.language_model)
        return heard.live() if self.clock == Clock.live else heard


def wordings(suite: str):
    """The instructions a suite speaks, in order: a benchmark suite's tasks (each with its suite, name and
    instruction), or the held-out rewordings (`paraphrases`: speech/paraphrases.py)."""
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.speech.paraphrases import paraphrases

    return paraphrases() if suite == PARAPHRASES else suite_tasks(suite)


def wav_bytes(pcm) -> bytes:
    """16-bit mono PCM at SAMPLE_RATE as a WAV file (no timestamp: the same samples, the same bytes)."""
    out = io.BytesIO()
    with wave.open(out, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(SAMPLE_RATE)
        w.writeframes(pcm.tobytes())
    return out.getvalue()


class SpeechStage(Stage[SpeechConfig]):
    name = "speech"
    schema = SPEECH_INSTRUCTIONS
    templates = {"shard": paths.SHARD}
    unit = "suite"

    def plan(self) -> Plan:
        """One job per suite; an unknown suite or task index is one line before anything is spoken."""
        from premover_data.speech.synthesis import speak

        from premover_data.io import sha256_file

        config = self.config
        # a voice, model or engine that cannot speak: one line now
        speak("ready", config.engine, config.voice or config.engine.default_voice, config.engine.neutral_control,
              config.xtts_model)
        inputs, files = {}, []  # the models' files (and a cloned voice, the rewordings): the stage's inputs
        if config.recogniser == Recogniser.faster_whisper:
            from premover_data.speech.recognition import whisper
            from premover_data.speech.whisper_models import model_checksums

            whisper(config.whisper_model)  # a folder that is no model, or no faster-whisper: one line now
            inputs.update(model_checksums(config.whisper_model))
        if config.engine == Engine.xtts:
            from premover_data.speech.xtts import model_files

            files += model_files(config.xtts_model) + ([Path(config.voice)] if Path(config.voice).is_file() else [])
        if PARAPHRASES in config.suites:
            files.append(PARAPHRASES_FILE)
        inputs.update({str(f): sha256_file(f) for f in files})
        jobs = []
        for suite in config.suites:
            tasks = wordings(suite)
            for index in config.tasks:
                if not 0 <= index < len(tasks):
                    raise ConfigError(f"--tasks {index}: {suite} has tasks 0-{len(tasks) - 1}")
            indices = list(config.tasks) or list(range(len(tasks)))
            jobs.append(self.job(len(jobs), inputs, {"suite": suite, "tasks": indices}, size=1))
        clock = ({"clock": "live: the recogniser's decode times measured on this machine, so not byte-reproducible",
                  "reproducible": False} if config.clock == Clock.live else {})
        return Plan(jobs, facts={"recogniser": config.recognised_by, "engine": config.spoken_by, **clock})

    def run_one(self, job: Job, state) -> ShardResult:
        from premover_data.rollout.delivery import instruction_words
        from premover_data.speech.recognition import arrivals, said_times, stream_error_rate, word_error_rate
        from premover_data.speech.synthesis import synthesise

        config, suite = self.config, job.work["suite"]
        tasks, rows, seconds = wordings(suite), [], 0.0
        voice = config.voice or config.engine.default_voice
        for index in job.work["tasks"]:
            task = tasks[index]
            words = instruction_words(task.instruction)
            spoken = synthesise(" ".join(words), config.engine, voice, config.wpm, config.xtts_model)
            started = time.perf_counter()
            heard = config.recognise(spoken.pcm)
            seconds += time.perf_counter() - started
            said = said_times(spoken.pcm, words)
            # what the stream held as the audio ended (on the live clock, a partial may come after)
            heard_by_end = [text for t, text in heard.partials if t <= spoken.duration_s + 1e-9]
            rows.append({
                "suite": task.suite, "task_index": index, "task": task.name, "instruction": " ".join(words),
                "engine": config.spoken_by, "target_wpm": config.wpm, "control": spoken.control,
                "duration_s": spoken.duration_s, "active_start_s": float(spoken.active_s[0]),
                "active_end_s": float(spoken.active_s[1]), "wpm": spoken.wpm,
                "audio_sha256": hashlib.sha256(spoken.pcm.tobytes()).hexdigest(),
                "audio": wav_bytes(spoken.pcm) if config.keep_audio else None, "recogniser": config.recognised_by,
                "chunk_s": config.chunk_s, "clock": config.clock,
                "partials": [{"time_s": t, "text": text} for t, text in heard.partials],
                "words": [vars(w) for w in heard.words], "transcript": heard.text, "final_s": heard.final_s,
                "wer": word_error_rate(" ".join(words), heard.text),
                "live_wer": word_error_rate(" ".join(words), heard_by_end[-1] if heard_by_end else ""),
                "said_s": said,
                "stream_wer": None if said is None else stream_error_rate(words, said, heard.partials),
                "revisions": heard.revisions(),
                "arrival_s": arrivals(words, heard, heard.final_s),
                "decode_s": [s for _, s in heard.decoded] if config.clock == Clock.live else None})
        audio_s = sum(r["duration_s"] for r in rows)
        result = self.result(job, len(rows), [self.write_rows(job, rows)])
        return replace(result, timing={"recognition_seconds": seconds, "audio_seconds": audio_s})

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        import numpy as np
        import pyarrow.parquet as pq

        from premover_data.language.hypotheses import write_hypotheses
        from premover_data.rollout.delivery import write_schedule

        rows = [r for res in results for r in pq.read_table(self.out / next(iter(res.files))).to_pylist()]
        heard_by = self.config.recognised_by
        write_schedule(self.out / "schedule.json", {r["instruction"]: r["arrival_s"] for r in rows}, heard_by)
        write_hypotheses(self.out / "hypotheses.json",  # the final hypothesis once its pass has ended
                         {r["instruction"]: {"partials": [(p["time_s"], p["text"]) for p in r["partials"]],
                                             "final": (r["final_s"], r["transcript"])} for r in rows}, heard_by)

        def summary(group: list[dict]) -> dict:
            return {"instructions": len(group), "wer": float(np.mean([r["wer"] for r in group])),
                    "live_wer": float(np.mean([r["live_wer"] for r in group])),
                    "stream_wer": float(np.mean(stream)) if (stream := [r["stream_wer"] for r in group
                                                                        if r["stream_wer"] is not None]) else None,
                    "wpm": float(np.mean([r["wpm"] for r in group])),
                    # how long after the audio's end the final hypothesis came (0 on the audio clock)
                    "final_lag_s": float(np.mean([r["final_s"] - r["duration_s"] for r in group])),
                    "revisions": float(np.mean([r["revisions"] for r in group]))}

        suites = {s: summary([r for r in rows if r["suite"] == s]) for s in dict.fromkeys(r["suite"] for r in rows)}
        overall = summary(rows) if rows else {}
        spent = {k: sum(r.timing.get(k, 0.0) for r in results) for k in ("recognition_seconds", "audio_seconds")}
        return self.conclude(
            results, run, info=run.plan.facts, report={"overall": overall, "suites": suites},
            timing={**spent, "real_time_factor": spent["recognition_seconds"] / max(spent["audio_seconds"], 1e-9)},
            headline=(f"{len(rows)} instructions spoken at {self.config.wpm:g} WPM ({self.config.spoken_by}): "
                      f"word error rate {overall.get('wer', 0):.2f} (the live stream's as the audio ended: "
                      f"{overall.get('live_wer', 0):.2f}; its partials' against the words said by then: "
                      f"{overall.get('stream_wer') or 0:.2f}), {overall.get('wpm', 0):.0f} WPM measured, "
                      f"{overall.get('revisions', 0):.1f} revisions each"
                      + (f", the final {overall.get('final_lag_s', 0):.2f} s after the audio on the live clock"
                         if self.config.clock == Clock.live else "")
                      + f"; schedule: {self.out / 'schedule.json'}, "
                      f"hypotheses: {self.out / 'hypotheses.json'}"))
